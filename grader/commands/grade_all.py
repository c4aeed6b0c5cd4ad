"""Grade a whole class: every submission in a folder, in parallel, resumable.

    python -m grader grade-all SUBMISSIONS --out-dir DIR [-j 2] [-p 1,2,3] [--shard K/N]
                              [--time-limit-per-problem S] [--total-time-limit S] [--regrade]
    python -m grader grade-all --merge DIR1 DIR2 ... --out-dir OUT

SUBMISSIONS holds one folder or .zip per submission, or is Gradescope's "Export
Submissions" download (unzipped): submission_metadata.yml beside one submission_<id>/ folder
per submission; the students' names, SIDs and emails then come from the metadata. Each
submission is graded by `python -m grader grade` in its own process (its limits and isolation apply);
--jobs of them run at once. An interrupted run (Ctrl+C, a reboot) resumes where it stopped:
a submission whose results file is complete is not graded again (--regrade to redo all).

Writes into DIR:
    results/<submission>.json   grade's results, one per submission
    grades.csv                  one row per submission: students, one column per part, total
    scores.png                  the distribution of each part's score over the class
    report.md                   the class's scores per part and the most common failing tests

A class across machines: --shard K/N grades only shard K of N (a submission's shard is a hash
of its name, so adding a submission moves no other) and writes results/ and shard-K-of-N.json
into DIR (no class outputs); --merge then merges the shards' folders into one DIR that holds
what one run over the whole class writes (grader/class_report.py).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
if str(REPO_ROOT) not in sys.path:  # run as a file: the grader package is two folders up
    sys.path.insert(0, str(REPO_ROOT))
from grader import cli, layout, tripwire  # noqa: E402
from grader.class_report import MergeError, merge, shard_name, shard_of, write_outputs, write_shard_record  # noqa: E402
from grader.grading import Options  # noqa: E402
from grader.results import SCHEMA, write_json  # noqa: E402
from grader.sandbox.accounts import STUDENT_USER  # noqa: E402
from grader.setup_checks import SetupError, add_user_command, check_setup  # noqa: E402
from grader.testlist import build_manifest  # noqa: E402


PROG, NAME = "python -m grader grade-all", "grader grade-all"   # usage line, error prefix


# --------------------------------------------------------------------------- the submissions
def _load_metadata(path: Path) -> dict:
    """Gradescope's submission_metadata.yml: {folder: {"names", "sids", "emails"}}."""
    try:
        import yaml
    except ImportError:
        print(f"{NAME}: PyYAML is not installed: students are named by folder", file=sys.stderr)
        return {}

    class Loader(yaml.SafeLoader):
        pass

    # Gradescope writes Ruby-tagged objects in places; read them as plain mappings.
    Loader.add_multi_constructor("!", lambda loader, suffix, node: (
        loader.construct_mapping(node) if isinstance(node, yaml.MappingNode) else
        loader.construct_sequence(node) if isinstance(node, yaml.SequenceNode) else
        loader.construct_scalar(node)))
    try:
        data = yaml.load(path.read_text(encoding="utf-8"), Loader=Loader) or {}
    except (yaml.YAMLError, OSError, UnicodeDecodeError) as exc:
        print(f"{NAME}: cannot read {path} ({exc}): students are named by folder", file=sys.stderr)
        return {}
    found = {}
    for folder, record in data.items() if isinstance(data, dict) else ():
        record = record if isinstance(record, dict) else {}
        people = record.get(":submitters") or record.get("submitters") or []
        get = lambda p, key: str(p.get(f":{key}") or p.get(key) or "") if isinstance(p, dict) else ""
        found[str(folder)] = {"names": "; ".join(get(p, "name") for p in people),
                              "sids": "; ".join(get(p, "sid") for p in people),
                              "emails": "; ".join(get(p, "email") for p in people)}
    return found


def find_submissions(folder: Path) -> list[dict]:
    """[{"id", "path", "names", "sids", "emails"}], sorted by id."""
    meta_file = folder / "submission_metadata.yml"
    meta = _load_metadata(meta_file) if meta_file.is_file() else {}
    subs = []
    for path in sorted(folder.iterdir()):
        if path.name.startswith((".", "__MACOSX")) or not (path.is_dir() or path.suffix.lower() == ".zip"):
            continue
        sid = re.sub(r"[^A-Za-z0-9_.-]", "_", path.stem if path.is_file() else path.name)
        info = meta.get(path.name) or meta.get(path.stem) or {}
        subs.append({"id": sid, "path": str(path), "names": info.get("names", ""),
                     "sids": info.get("sids", ""), "emails": info.get("emails", "")})
    ids = Counter(s["id"] for s in subs)
    for s in subs:                      # "alice/" and "alice.zip": keep both apart
        if ids[s["id"]] > 1 and s["path"].lower().endswith(".zip"):
            s["id"] += "_zip"
    return subs


def is_complete(path: Path, digest: str) -> bool:
    """A results file that a resumed run may keep: complete, same test list, no setup error."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return (data.get("schema") == SCHEMA and data.get("complete") is True
            and not data.get("setup_error") and data.get("manifest_digest") == digest)


# --------------------------------------------------------------------------- grading
_USERS = None  # a queue of the student users free for a job (root only), see _job_users


def _job_users(jobs: int) -> list[str]:
    """As root: one unprivileged user per parallel job, grader-student, grader-student2, ...
    (those that exist). Jobs that share a user share its process limit (RLIMIT_NPROC)."""
    if os.geteuid() != 0:
        return []
    import pwd
    names = [STUDENT_USER] + [f"{STUDENT_USER}{i}" for i in range(2, jobs + 1)]
    found = []
    for name in names:
        try:
            pwd.getpwnam(name)
            found.append(name)
        except KeyError:
            pass
    return found


def _grade_one(sub: dict, out: Path, manifest_path: Path, args) -> dict:
    cmd = [sys.executable, "-m", "grader", "grade", sub["path"], "--out", str(out),
           "--quiet", "--manifest", str(manifest_path), "--problems", args.problems,
           "--time-limit-per-problem", str(args.per_problem), "--total-time-limit", str(args.total)]
    if args.only:
        cmd += ["--only", args.only]
    user = _USERS.get() if _USERS is not None else None
    if user:
        cmd += ["--run-as", user]   # a user per job: one submission's processes never crowd another's
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, stdin=subprocess.DEVNULL)
    finally:
        if user:
            _USERS.put(user)
    if not out.is_file():   # grade always writes one; if it could not even start, say so
        write_json(out, {"schema": SCHEMA, "submission": sub["path"], "complete": False,
                               "setup_error": f"grader grade failed (exit {proc.returncode}): "
                                              f"{proc.stderr[-2000:]}", "tests": [], "parts": {},
                               "e2e": {}, "score": 0.0, "max_score": 0.0})
    return json.loads(out.read_text(encoding="utf-8"))


class _Progress:
    """tqdm's bar when it is installed, else one line rewritten in place."""

    def __init__(self, total: int, done: int):
        self.total, self.n = total, done
        try:
            from tqdm import tqdm
            self.bar = tqdm(total=total, initial=done, unit="submission", dynamic_ncols=True)
        except ImportError:
            self.bar = None
            self._line("")

    def _line(self, last: str):
        print(f"\rgraded {self.n}/{self.total} {last[:60]:<60}", end="", file=sys.stderr, flush=True)

    def update(self, last: str):
        self.n += 1
        if self.bar is not None:
            self.bar.set_postfix_str(last[:40])
            self.bar.update(1)
        else:
            self._line(last)

    def close(self):
        if self.bar is not None:
            self.bar.close()
        else:
            print(file=sys.stderr)


def _warn_not_graded(results: dict, again: str) -> None:
    """Say which submissions' grading did not complete (a setup error on the node, a grade
    killed by the OOM killer): grades.csv holds them, with zero points, as one run would."""
    failed = [sid for sid, r in results.items() if r.get("complete") is not True or r.get("setup_error")]
    if failed:
        print(f"{NAME}: warning: {len(failed)} submission(s) not completely graded, with 0 points in "
              f"grades.csv: {', '.join(failed[:10])}{', ...' if len(failed) > 10 else ''}; {again}",
              file=sys.stderr)


# --------------------------------------------------------------------------- the command
def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("submissions", nargs="?",
                        help="folder of submissions (folders or .zip files, or a Gradescope export)")
    parser.add_argument("--out-dir", required=True, metavar="DIR",
                        help="folder for results/, grades.csv, scores.png, report.md")
    parser.add_argument("-j", "--jobs", type=int, metavar="N", default=max(1, (os.cpu_count() or 2) // 2),
                        help="submissions graded at once (default: half the CPU cores)")
    parser.add_argument("-p", "--problems", default="1,2,3", metavar="1,2,3", help="problems to grade, e.g. 1,3 (default 1,2,3)")
    parser.add_argument("--time-limit-per-problem", dest="per_problem", type=float, default=Options.per_problem, metavar="S",
                        help=f"grade's --time-limit-per-problem (default {Options.per_problem:g})")
    parser.add_argument("--total-time-limit", dest="total", type=float, default=Options.total, metavar="S",
                        help=f"grade's --total-time-limit, per submission (default {Options.total:g})")
    parser.add_argument("--regrade", action="store_true", help="grade every submission again")
    parser.add_argument("--shard", metavar="K/N", default=None,
                        help="grade only shard K of N (1-based; by a hash of each submission's name), "
                             "for a class graded on several machines; then --merge")
    parser.add_argument("--merge", nargs="+", metavar="DIR", default=None,
                        help="merge the --out-dir folders of every shard into --out-dir (grades nothing)")
    parser.add_argument("--only", default=None, help=argparse.SUPPRESS)  # -k subset: the kit's own tests
    cli.moved(parser, "--out", NAME, "grade-all writes a folder: use --out-dir DIR")
    args = parser.parse_args(argv)
    if args.merge is not None:
        if args.submissions is not None or args.shard is not None:
            parser.error("--merge grades nothing: name the shards' folders and --out-dir only")
        return args
    if args.submissions is None:
        parser.error("name the folder of submissions (or --merge the folders of a class's shards)")
    args.problems = ",".join(map(str, cli.problem_list(parser, args.problems)))
    args.shard = cli.shard(parser, args.shard)
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    out = Path(args.out_dir)
    if args.merge is not None:
        try:
            merged = merge([Path(d) for d in args.merge], out)
        except MergeError as exc:
            print(f"{NAME}: {exc}", file=sys.stderr)
            return 2
        print(f"merged {len(args.merge)} folder(s); wrote {out / 'grades.csv'}, {out / 'scores.png'}, "
              f"{out / 'report.md'}")
        _warn_not_graded(merged["results"], "run their shards' grade-all --shard K/N commands again (they grade them again), "
                         "then --merge again")
        return 0
    src = Path(args.submissions)
    if not src.is_dir():
        print(f"{NAME}: {src} is not a folder of submissions", file=sys.stderr)
        return 2
    tripwire.forbid(src.resolve(), allow=layout.own_code())  # the class's files are data to this process
    subs = find_submissions(src)
    if not subs:
        print(f"{NAME}: {src} holds no submission (a folder or a .zip per submission)", file=sys.stderr)
        return 2
    mine = [s for s in subs if args.shard is None or shard_of(s, args.shard[1]) == args.shard[0]]
    (out / "results").mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o700)  # grades and submissions' results: for the grader only
    try:
        check_setup([int(n) for n in args.problems.split(",")])
        manifest = build_manifest(args.only)
    except SetupError as exc:
        print(f"{NAME}: {exc}", file=sys.stderr)
        return 3
    # One file per shard: shards may share DIR (machines sharing a folder) without racing.
    manifest_path = out / (f"manifest-{shard_name(*args.shard)}.json" if args.shard else "manifest.json")
    write_json(manifest_path, manifest)
    if args.shard:
        write_shard_record(out, *args.shard, subs, manifest["digest"], finished=False)

    results, todo = {}, []
    for s in mine:
        path = out / "results" / f"{s['id']}.json"
        if not args.regrade and is_complete(path, manifest["digest"]):
            results[s["id"]] = json.loads(path.read_text(encoding="utf-8"))
        else:
            todo.append(s)
    if results:
        print(f"{len(results)} submissions already graded (resumed); {len(todo)} to grade", file=sys.stderr)
    global _USERS
    users = _job_users(args.jobs)
    if users and src.resolve().stat().st_mode & 0o005:
        print(f"{NAME}: warning: {src} is readable by other users, the student user included "
              f"(one student's code could read the others' submissions): chmod o-rwx {src}",
              file=sys.stderr)
    if users and len(users) < args.jobs:
        print(f"{NAME}: warning: {args.jobs} jobs share {len(users)} student user(s), so they "
              "take turns (one grading per student user at a time); for one "
              f"each, create {', '.join(f'{STUDENT_USER}{i}' for i in range(len(users) + 1, args.jobs + 1))} "
              f"(e.g. {add_user_command(STUDENT_USER + str(args.jobs))})", file=sys.stderr)
    if users:  # fewer users than jobs: a job waits for a free user (one grading per user)
        import queue
        _USERS = queue.Queue()
        for name in users[:args.jobs]:
            _USERS.put(name)
    t0 = time.monotonic()
    progress = _Progress(len(mine), len(results))
    try:
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            futures = {pool.submit(_grade_one, s, out / "results" / f"{s['id']}.json", manifest_path, args): s
                       for s in todo}
            for future in as_completed(futures):
                s = futures[future]
                r = future.result()
                results[s["id"]] = r
                progress.update(f"{s['id']}: {r.get('score', 0):g}/{r.get('max_score', 0):g}")
    except KeyboardInterrupt:
        progress.close()
        print("interrupted: run the same command again to grade the rest", file=sys.stderr)
        return 130
    progress.close()
    for warning in sorted({w for r in results.values() for w in r.get("warnings", [])}):
        print(f"{NAME}: warning: {warning}", file=sys.stderr)
    took = time.monotonic() - t0
    if args.shard:
        write_shard_record(out, *args.shard, subs, manifest["digest"], finished=True)
        k, n = args.shard
        print(f"shard {k}/{n}: graded {len(todo)} submissions in {took:.0f} s; {len(results)} of the "
              f"class's {len(subs)} are in this shard; when every shard is done: {PROG} --merge "
              f"DIR1 ... DIR{n} --out-dir OUT")
        return 0
    write_outputs(subs, results, out)
    _warn_not_graded(results, "run the same command again (it grades them again)")
    print(f"graded {len(todo)} submissions in {took:.0f} s ({len(results)} in all); wrote "
          f"{out / 'grades.csv'}, {out / 'scores.png'}, {out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
