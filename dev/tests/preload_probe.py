"""Run as the test process of runner.start_test_process (`python -m preload_probe OUT`): what
this process and the zygote forked before it hold, written as JSON to OUT."""
import json
import os
import re
import sys


def memory_holds(pid: int, needle: bytes) -> bool:
    """Whether any writable mapping of process pid holds needle (read as root)."""
    with open(f"/proc/{pid}/maps") as maps, open(f"/proc/{pid}/mem", "rb", 0) as mem:
        for line in maps:
            f = line.split()
            if not f[1].startswith("rw"):
                continue
            a, b = (int(v, 16) for v in f[0].split("-"))
            try:
                mem.seek(a)
                if needle in mem.read(b - a):
                    return True
            except (OSError, ValueError, OverflowError):
                continue
    return False


def main(out: str) -> None:
    import grader
    from grader.sandbox import processes
    secret = os.environ["PRELOAD_PROBE_SECRET"].encode()
    pid = int(os.environ["KIT_ZYGOTE"].split(":")[0])
    with open(f"/proc/{pid}/stat") as f:
        parent = int(re.sub(r"^.*\) ", "", f.read()).split()[1])
    zygote = processes.zygote()  # adopts the forked zygote
    report = {
        "own_secret": os.environ.get("PRELOAD_PROBE_SECRET"),
        "grader": grader.__file__, "cwd": os.getcwd(), "argv": sys.argv,
        "zygote_pid": pid, "adopted_pid": zygote.proc.pid, "zygote_parent": parent, "me": os.getpid(),
        "zygote_environ_holds": secret in open(f"/proc/{pid}/environ", "rb").read(),
        "zygote_memory_holds": memory_holds(pid, secret),
        "my_memory_holds": memory_holds(os.getpid(), secret),
        "tensorflow_preloaded": "tensorflow" in sys.modules,
    }
    processes.close()
    with open(out, "w") as f:
        json.dump(report, f)


if __name__ == "__main__":
    main(sys.argv[1])
