"""grader/slurm/grade_array.sbatch on a real one-node Slurm: a class graded in a job array, a
task cancelled mid-run and rerun alone, the merge as a dependent job.

The fixture starts munged, slurmctld and slurmd (Debian's slurm-wlm and munge; .ci/slurm.sh
installs them) on loopback, with their key, state, spool and logs in a temporary folder and a
slurm.conf of their own (SLURM_CONF), and stops them after the tests whatever happened. The
class is test_grade_all.py's (the reference, the starter, a single-mistake mutant and a zip
that does not open), Problem 1 only, on its fast subset of tests plus 1.ix's end-to-end check.
The script is submitted from the kit's folder exactly as docs/grading.md says, with only the
resources lowered to fit this machine. Skipped, saying why, without Slurm, root or the data.
"""
import csv
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from grader import kit
import test_grade_all

REPO = kit.REPO_ROOT
SCRIPT = "grader/slurm/grade_array.sbatch"
ONLY = test_grade_all.ONLY + " or test_hog_svm_end_to_end"   # and 1.ix, an end-to-end check
# The script's resources, lowered to fit a small machine (sbatch's options win over #SBATCH).
SMALL = ["--cpus-per-task=1", "--mem=100M", "--time=00:15:00"]
DAEMONS = ("munged", "slurmctld", "slurmd", "sbatch", "scontrol", "scancel", "sinfo", "squeue")
DONE = {"COMPLETED", "FAILED", "CANCELLED", "TIMEOUT", "NODE_FAIL", "OUT_OF_MEMORY", "BOOT_FAIL",
        "DEADLINE", "PREEMPTED"}

SLURM_CONF = """\
ClusterName=kit-test
SlurmctldHost=localhost(127.0.0.1)
SlurmctldPort={ctld_port}
SlurmdPort={slurmd_port}
CommunicationParameters=NoInAddrAny,NoCtldInAddrAny
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={tmp}/munge/munge.socket
StateSaveLocation={tmp}/state
SlurmdSpoolDir={tmp}/spool
SlurmctldPidFile={tmp}/slurmctld.pid
SlurmdPidFile={tmp}/slurmd.pid
SlurmctldLogFile={tmp}/log/slurmctld.log
SlurmdLogFile={tmp}/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/builtin
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
MailProg=/bin/true
ReturnToService=2
KillWait=5
MinJobAge=3600
NodeName=localhost NodeAddr=127.0.0.1 CPUs={cpus} RealMemory=1000 State=UNKNOWN
PartitionName=test Nodes=localhost Default=YES MaxTime=INFINITE State=UP
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _steps(conf: Path) -> list[int]:
    """The live slurmstepd processes of this cluster (they carry its SLURM_CONF)."""
    found = []
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            if (proc / "comm").read_text().strip() == "slurmstepd" and \
                    f"SLURM_CONF={conf}".encode() in (proc / "environ").read_bytes().split(b"\0"):
                found.append(int(proc.name))
        except OSError:
            pass
    return found


def _wait(what: str, ready, timeout: float, logs=()):
    """Poll ready() until it returns something true; fail naming `what` (and the daemons' logs)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = ready()
        if value:
            return value
        time.sleep(0.5)
    tails = "".join(f"\n--- {p}\n{p.read_text(errors='replace')[-1500:]}" for p in logs if p.is_file())
    pytest.fail(f"{what}: not within {timeout:g} s{tails}")


class Slurm:
    """A one-node cluster of this machine; its commands run with its slurm.conf."""

    def __init__(self, tmp: Path):
        self.tmp, self.procs = tmp, []
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")}
        self.env["SLURM_CONF"] = str(tmp / "slurm.conf")
        self.env["PATH"] = self.env.get("PATH", "/usr/bin:/bin") + ":/usr/sbin:/sbin"
        self.env["PYTHON"] = sys.executable   # the jobs run the interpreter running these tests
        self.logs = [tmp / "log" / n for n in ("munged.log", "slurmctld.log", "slurmd.log")]

    def start(self):
        tmp = self.tmp
        for d in ("munge", "state", "spool", "log"):
            (tmp / d).mkdir(mode=0o700)
        key = tmp / "munge" / "munge.key"
        key.write_bytes(os.urandom(1024))
        key.chmod(0o400)
        (tmp / "slurm.conf").write_text(SLURM_CONF.format(
            tmp=tmp, ctld_port=_free_port(), slurmd_port=_free_port(), cpus=os.cpu_count() or 1))
        munge = tmp / "munge" / "munge.socket"
        self._daemon("munged", "-F", "--force", f"--socket={munge}", f"--key-file={key}",
                     f"--log-file={tmp}/log/munged.log", f"--pid-file={tmp}/munge/munged.pid",
                     f"--seed-file={tmp}/munge/munged.seed")
        _wait("munged's socket", munge.exists, 20, self.logs)
        self._daemon("slurmctld", "-D", "-f", str(tmp / "slurm.conf"))
        self._daemon("slurmd", "-D", "-N", "localhost", "-f", str(tmp / "slurm.conf"))
        _wait("the node up and idle", lambda: self.run("sinfo", "-h", "-n", "localhost", "-o", "%T",
                                                       check=False).stdout.strip() == "idle", 60, self.logs)

    def _daemon(self, name, *args):
        out = open(self.tmp / "log" / f"{name}.out", "wb")
        self.logs.append(self.tmp / "log" / f"{name}.out")
        self.procs.append(subprocess.Popen([shutil.which(name, path=self.env["PATH"]), *args],
                                           stdout=out, stderr=subprocess.STDOUT, env=self.env))
        out.close()

    def stop(self):
        """Cancel every job (a job's processes outlive slurmd), then stop the daemons."""
        if len(self.procs) == 3:
            self.run("scancel", "--user=root", check=False)
            end = time.monotonic() + 30
            # a job's slurmstepd reports to slurmd as it ends: let it, before slurmd goes
            while time.monotonic() < end and (self.run("squeue", "-h", check=False).stdout.strip()
                                              or _steps(self.tmp / "slurm.conf")):
                time.sleep(0.5)
        for proc in reversed(self.procs):
            proc.terminate()
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    def run(self, *cmd, check=True):
        proc = subprocess.run(cmd, capture_output=True, text=True, env=self.env, timeout=60)
        if check:
            assert proc.returncode == 0, f"{' '.join(cmd)} exited {proc.returncode}: {proc.stderr}"
        return proc

    def sbatch(self, *args, env=None) -> str:
        """Submit the kit's script from the kit's folder, as a TA does; the job's id."""
        cmd = ["sbatch", "--parsable", *SMALL, *args]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=60,
                              env={**self.env, **(env or {})})
        assert proc.returncode == 0, f"sbatch exited {proc.returncode}: {proc.stderr}"
        return proc.stdout.strip().split(";")[0]

    def jobs(self, job: str) -> dict:
        """{array task (or job) id: {"JobState", "Reason", "ExitCode", ...}} of a job."""
        out = self.run("scontrol", "show", "job", "-o", job, check=False).stdout
        found = {}
        for line in out.splitlines():
            fields = dict(re.findall(r"(\w+)=(\S*)", line))
            found[fields.get("ArrayTaskId", fields.get("JobId"))] = fields
        return found

    def wait_done(self, job: str, timeout: float) -> dict:
        def done():
            tasks = self.jobs(job)
            return tasks if tasks and all(t["JobState"] in DONE for t in tasks.values()) and \
                not any("-" in k or "," in k for k in tasks) else None
        return _wait(f"job {job} to end", done, timeout, self.logs)


@pytest.fixture(scope="module")
def slurm(tmp_path_factory):
    missing = [n for n in DAEMONS if not shutil.which(n, path=os.environ.get("PATH", "") + ":/usr/sbin:/sbin")]
    if missing:
        pytest.skip(f"Slurm is not installed ({', '.join(missing)} missing): bash .ci/slurm.sh installs "
                    "Debian's slurm-wlm and munge")
    if os.geteuid() != 0:
        pytest.skip("a one-node Slurm runs its daemons as root (and the grader its student users)")
    if not (kit.datasets_dir() / "P1_pedestrians").exists():
        pytest.skip(f"the course data is not at {kit.datasets_dir()}")
    cluster = Slurm(tmp_path_factory.mktemp("slurm"))
    try:
        cluster.start()
        yield cluster
    finally:
        cluster.stop()


def _log(cluster, name: str) -> str:
    path = cluster.tmp / name
    return path.read_text(errors="replace") if path.is_file() else f"(no {path})"


def _complete(path: Path) -> bool:
    try:
        return json.loads(path.read_text(encoding="utf-8")).get("complete") is True
    except (OSError, ValueError):
        return False


def test_a_node_that_cannot_grade_fails_its_task_with_the_reason(slurm):
    out, empty = slurm.tmp / "no-data", slurm.tmp / "empty"
    empty.mkdir()
    job = slurm.sbatch("--array=1", f"--output={slurm.tmp}/no-data-%A_%a.out",
                       SCRIPT, "2", str(slurm.tmp / "nowhere"), str(out), env={"KIT_DATASETS": str(empty)})
    task = slurm.wait_done(job, 120)["1"]
    log = _log(slurm, f"no-data-{job}_1.out")
    assert (task["JobState"], task["ExitCode"]) == ("FAILED", "3:0"), f"{task}\n{log}"
    assert "data set(s) missing" in log and str(empty) in log, log
    assert not out.exists(), "nothing is graded on a node that failed its check"


@pytest.mark.slow
@pytest.mark.timeout(900)  # three gradings in a row, each task's check first: past 300 s on 2 loaded cores
def test_a_class_by_a_slurm_array_with_a_task_cancelled_and_rerun(slurm):
    t0 = time.monotonic()
    src, out = slurm.tmp / "class", slurm.tmp / "grades"
    test_grade_all._class(src)
    src.chmod(0o700)   # the student user reads no other submission
    grade = [SCRIPT, "2", str(src), str(out), "-p", "1", "--only", ONLY]
    array = slurm.sbatch("--array=1-2", f"--output={slurm.tmp}/slurm-%A_%a.out", *grade)
    merge = slurm.sbatch(f"--dependency=afterok:{array}", f"--output={slurm.tmp}/slurm-%j.out",
                         SCRIPT, "--merge", str(out))
    # Shard 2 holds three of the four (test_grade_all pins the hash); cancel its task once it
    # has graded one of them.
    shard2 = out / "shard-2" / "results"
    _wait("a first result of shard 2", lambda: any(map(_complete, shard2.glob("*.json"))), 240,
          [slurm.tmp / f"slurm-{array}_2.out"])
    slurm.run("scancel", f"{array}_2")
    tasks = slurm.wait_done(array, 240)
    assert tasks["1"]["JobState"] == "COMPLETED", f"{tasks['1']}\n{_log(slurm, f'slurm-{array}_1.out')}"
    assert tasks["2"]["JobState"] == "CANCELLED", tasks["2"]
    kept = {p: p.stat().st_mtime_ns for p in (out / "shard-1" / "results").glob("*.json")}
    kept.update({p: p.stat().st_mtime_ns for p in shard2.glob("*.json") if _complete(p)})
    assert len(kept) in (2, 3), f"shard 1's one, and shard 2's graded before the cancel: {kept}"
    record = json.loads((out / "shard-2" / "shard-2-of-2.json").read_text())
    assert record["finished"] is False, "a cancelled shard's record says it has not finished"
    _wait("the merge to wait for ever", lambda: slurm.jobs(merge)[merge]["Reason"] == "DependencyNeverSatisfied", 30)

    # The merge refuses the unfinished shard and writes no grades; the task alone is rerun.
    proc = test_grade_all._run_grade_all("--merge", str(out / "shard-1"), str(out / "shard-2"),
                                         "--out-dir", str(out / "class"))
    assert proc.returncode == 2 and "shard 2/2" in proc.stderr and "has not finished" in proc.stderr, proc.stderr
    assert not (out / "class" / "grades.csv").exists()
    slurm.run("scancel", merge)
    rerun = slurm.sbatch("--array=2", f"--output={slurm.tmp}/slurm-%A_%a.out", *grade)
    merge = slurm.sbatch(f"--dependency=afterok:{rerun}", f"--output={slurm.tmp}/slurm-%j.out",
                         SCRIPT, "--merge", str(out))
    assert slurm.wait_done(merge, 360)[merge]["JobState"] == "COMPLETED", _log(slurm, f"slurm-{merge}.out")
    assert slurm.jobs(rerun)["2"]["JobState"] == "COMPLETED"

    # The per-task logs: the node's check, then the grading; the rerun resumed its own shard.
    first, cancelled = _log(slurm, f"slurm-{array}_1.out"), _log(slurm, f"slurm-{array}_2.out")
    again = _log(slurm, f"slurm-{rerun}_2.out")
    assert "ready to grade: Problem 1" in first and "shard 1/2: graded 1 submissions" in first, first
    assert "CANCELLED" in cancelled, cancelled
    resumed = len(kept) - 1
    assert "ready to grade: Problem 1" in again, again
    assert f"{resumed} submissions already graded (resumed); {3 - resumed} to grade" in again, again
    assert f"shard 2/2: graded {3 - resumed} submissions" in again, again
    assert kept == {p: p.stat().st_mtime_ns for p in kept}, "what was graded is not graded again"
    assert "merged 2 folder(s)" in _log(slurm, f"slurm-{merge}.out")

    with open(out / "class" / "grades.csv", newline="") as f:
        rows = {r["submission"]: r for r in csv.DictReader(f)}
    assert sorted(rows) == [f"submission_10{i}" for i in (1, 2, 3, 4)], rows.keys()
    ada, starter, mutant, broken = (rows[f"submission_10{i}"] for i in (1, 2, 3, 4))
    maximum = float(ada["max_score"])
    assert maximum > 0 and float(ada["total"]) == maximum, f"the reference gets full marks: {ada}"
    assert float(starter["total"]) == 0 and float(broken["total"]) == 0, (starter, broken)
    assert "not a readable zip file" in broken["status"], broken
    assert float(mutant["1.vi"]) < float(ada["1.vi"]) and float(mutant["1.ii"]) == float(ada["1.ii"]), mutant
    # An end-to-end check's column says passed or failed, not a score of zero.
    assert ada["1.ix (end-to-end)"] == "passed" and starter["1.ix (end-to-end)"] == "failed", (ada, starter)
    print(f"\nthe class by a Slurm array, a task cancelled and rerun, merged: {time.monotonic() - t0:.0f} s")


# --------------------------------------------------------------------------- fast, no Slurm
def test_the_docs_show_the_shipped_script():
    """docs/grading.md's listing is the file itself, not a copy typed again."""
    text = (REPO / "docs" / "grading.md").read_text(encoding="utf-8")
    listing = re.search(rf"<!-- file:{SCRIPT} -->\n```bash\n(.*?)```\n", text, re.S)
    assert listing, f"docs/grading.md has no listing of {SCRIPT} after <!-- file:{SCRIPT} -->"
    assert listing.group(1) == (REPO / SCRIPT).read_text(encoding="utf-8"), \
        f"docs/grading.md's listing differs from {SCRIPT}: copy the file into it"


def test_the_script_outside_an_array_says_how_to_submit_it(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("SLURM_")}
    proc = subprocess.run(["bash", SCRIPT, "8", str(tmp_path / "class"), str(tmp_path / "out")],
                          cwd=REPO, capture_output=True, text=True, env=env, timeout=30)
    assert proc.returncode != 0 and "submit it as an array: sbatch --array=1-8" in proc.stderr, proc.stderr
    assert not (tmp_path / "out").exists(), "nothing is graded outside an array task"
