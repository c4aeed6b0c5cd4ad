"""Write the student starter kit from the reference solution kept in this repository.

    python -m grader make-starter [--out-dir build/starter] [--zip build/CS237B_HW1.zip]

Every graded region, between the original markers

    ######### Your code starts here #########
    ######### Your code ends here #########

keeps its comment lines (the part label and the hints) and loses every other line.
Where the region is a statement inside a function, it gets
``raise NotImplementedError("Problem N (part): implement <function>")`` so that running
unfinished code says which part to do. A region that cannot hold a statement (inside a
dict literal, say) is only emptied: the given code after it must check and raise.
What ships is the student's kit: the Problem folders, check.py and the self-checks (tests/
without the graders' ``test_*_grading.py`` files and points), tools/make_submission.py, the
students' README and a pyproject.toml of their own. The grader package and dev/ stay behind:
the shipped tests run the student's code in-process (tests/kit.py, tests/selfcheck.py).
"""
from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
if str(REPO_ROOT) not in sys.path:  # run as a file: the grader package is two folders up
    sys.path.insert(0, str(REPO_ROOT))
from grader import layout  # noqa: E402
from grader.regions import (END, LABEL_RE, START, Region, RegionError, find_regions,  # noqa: E402,F401
                            region_comment, solution_lines, strip_source)

# What a student gets: the Problem folders, the self-checks, the hand-in tools and the write-up template.
TOP_LEVEL = ["Problem_1", "Problem_2", "Problem_3", "tests", "tools", "writeup", "check.py", "README.md",
             "requirements.txt", "pyproject.toml", ".gitignore"]
# Graders' files inside those: the points table (students' checks give none) and the tests'
# grading set-up (students get a conftest.py of their own, at the root).
INSTRUCTOR_ONLY = ["tests/points.toml", "tests/conftest.py"]
# Students get their own README (setup, data, commands, self-checks, submission), not this
# repository's, and their own pytest set-up.
STUDENT_README = REPO_ROOT / "grader" / "starter_README.md"
STUDENT_FILES = {
    # At the root, so that `pytest` inside a Problem folder loads it too.
    "conftest.py": '''"""The self-checks' pytest plugin (tests/selfcheck.py): `python check.py 1.ii`, or pytest."""
pytest_plugins = ["selfcheck"]
''',
    "pyproject.toml": '''[project]
name = "cs237b-hw1"
version = "2026.1"
description = "CS237B HW1: learning-based perception and control, on TensorFlow 2 / Keras 3 and Gymnasium."
requires-python = "{requires}"
# The packages are in requirements.txt (`pip install -r requirements.txt`).

[tool.pytest.ini_options]
testpaths = ["tests"]
pythonpath = ["tests"]
# importlib mode: test files of different problems may share a basename.
addopts = "--import-mode=importlib -p no:cacheprovider"
filterwarnings = [
    "ignore::DeprecationWarning:keras.*",
    "ignore::DeprecationWarning:tensorflow.*",
    "ignore::DeprecationWarning:jupyter_client.*",
    "ignore::DeprecationWarning:pygame.*",
]
''',
}
PART_MARK_RE = re.compile(r"""mark\.part\(\s*["'](\d+)\.([ivxlc]+)["']""")


def kit_files(repo: Path = REPO_ROOT) -> list[Path]:
    """Files of the repository that go to students, relative to repo."""
    try:
        # safe.directory: a checkout owned by another account (a CI clone) is still listed.
        listed = subprocess.run(["git", "-c", f"safe.directory={repo}", "ls-files", "-co", "--exclude-standard"], cwd=repo,
                                capture_output=True, text=True, check=True).stdout.split("\n")
        files = [Path(p) for p in listed if p and (repo / p).is_file()]
    except (OSError, subprocess.CalledProcessError):  # not a git checkout
        files = [p.relative_to(repo) for p in repo.rglob("*") if p.is_file()]
    keep = []
    for rel in files:
        parts, posix = rel.parts, rel.as_posix()
        if parts[0] not in TOP_LEVEL or "__pycache__" in parts or rel.suffix in {".pyc", ".npz"}:
            continue
        if any(posix == p or posix.startswith(p + "/") for p in INSTRUCTOR_ONLY):
            continue
        if parts[0] == "tests" and rel.name.endswith("_grading.py"):
            continue
        keep.append(rel)
    return sorted(keep)


def write_starter(out: Path, repo: Path = REPO_ROOT) -> dict:
    """Write the starter kit to `out`; returns {relative path: [region messages]}."""
    out = Path(out)
    if out.exists():
        shutil.rmtree(out)
    report = {}
    for rel in kit_files(repo):
        src, dst = repo / rel, out / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        if rel.suffix == ".py":
            text = src.read_text(encoding="utf-8")
            if rel.parts[0].startswith("Problem_") and START in text:  # the regions live there
                text, regions = strip_source(text, rel.as_posix())
                report[rel.as_posix()] = [r.message + ("" if r.can_raise else " (no raise)")
                                          for r in regions]
            dst.write_text(text, encoding="utf-8")
        else:
            shutil.copy2(src, dst)
    requires = re.search(r'requires-python = "([^"]+)"', (repo / "pyproject.toml").read_text()).group(1)
    for rel, text in STUDENT_FILES.items():
        (out / rel).write_text(text.replace("{requires}", requires), encoding="utf-8")
    (out / "README.md").write_text(student_readme(out, report), encoding="utf-8")
    return report


def student_readme(out: Path, report: dict) -> str:
    """The starter's README: grader/starter_README.md with the parts table and what the shipped
    self-checks (the tests left in `out`) cover, counted from their part markers."""
    parts = {}  # "1.ii" -> (file, [what each region asks, from its label comment])
    for rel in report:
        text = (REPO_ROOT / rel).read_text(encoding="utf-8")
        for r in find_regions(text, rel):
            problem, roman = re.match(r"Problem (\d+) \(([ivxlc]+)\)", r.label).groups()
            comment = region_comment(text, r)  # runs until its first sentence ends
            label_text = " ".join(comment).split("):", 1)[1].strip()
            asks = re.split(r"\.\s+(?=[A-Z0-9])", label_text)[0].rstrip(".:")
            parts.setdefault(f"{problem}.{roman}", (Path(rel).name, []))[1].append(f"`{r.where}`: {asks}")
    checks = {}
    for test in sorted((out / "tests").rglob("test_*.py")):
        for problem, roman in PART_MARK_RE.findall(test.read_text(encoding="utf-8")):
            checks[f"{problem}.{roman}"] = checks.get(f"{problem}.{roman}", 0) + 1
    order = sorted(parts, key=layout.part_key)
    parts_rows = "\n".join(f"| {p} | `{parts[p][0]}` | {'<br>'.join(parts[p][1])} |"
                           for p in order)
    check_rows = "\n".join(
        f"| {p} | {checks[p]} test{'s' if checks[p] > 1 else ''} |" if p in checks
        else f"| {p} | not checked here (graded by the course staff) |" for p in order)
    text = STUDENT_README.read_text(encoding="utf-8")
    return text.replace("{{PARTS}}", parts_rows).replace("{{SELF_CHECKS}}", check_rows)


PROG, NAME = "python -m grader make-starter", "grader make-starter"   # usage line, error prefix


def main(argv=None):
    from grader import cli
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("--out-dir", default=str(REPO_ROOT / "build" / "starter"), metavar="DIR",
                        help="folder to write the starter kit to (replaced; default: build/starter in the repository)")
    parser.add_argument("--zip", default=None, metavar="FILE", help="also pack the kit into this .zip file")
    cli.moved(parser, "--out", NAME, "make-starter writes a folder: use --out-dir DIR (and --zip FILE for the zip)")
    args = parser.parse_args(argv)
    out = Path(args.out_dir).resolve()
    if out == REPO_ROOT or REPO_ROOT.is_relative_to(out):
        sys.exit(f"{NAME}: --out-dir {out} would overwrite the repository")
    try:
        report = write_starter(out)
    except RegionError as exc:
        sys.exit(f"{NAME}: {exc}")
    for rel, messages in report.items():
        print(f"{rel}:")
        for m in messages:
            print(f"    {m}")
    print(f"Starter kit written to {out} ({sum(map(len, report.values()))} graded regions)")
    if args.zip:
        with zipfile.ZipFile(args.zip, "w", zipfile.ZIP_DEFLATED) as zf:
            for p in sorted(out.rglob("*")):
                if p.is_file():
                    zf.write(p, Path("CS237B_HW1") / p.relative_to(out))
        print(f"Zipped to {args.zip}")


if __name__ == "__main__":
    main()
