"""Write the Gradescope autograder zip from this repository (instructors).

    python -m grader make-autograder [-o build/autograder.zip] [--datasets DIR | --no-datasets]

The zip follows Gradescope's autograder specification (files at the zip's root):

    setup.sh          installs Python 3.11 and requirements.txt, creates the user 'grader-student'
    run_autograder    grades /autograder/submission with `python -m grader grade` and writes
                      /autograder/results/results.json
    kit/              what grading needs of this repository: the Problem folders (reference
                      solution and given files), tests/problem_*, tests/*.py, tests/*.toml,
                      the grader package, requirements.txt, pyproject.toml, and the graded-test
                      list (build/grading/)
    datasets/         the course data (P1_pedestrians/, P2_cats_and_dogs/): grading never skips

Left out: dev/ (the gate's and the hostile suite's cases, benchmarks, the grader's own tests),
tools/, the README, CI files and every output the scripts write. The reference solution stays
in kit/: the trusted grading process needs it, and setup.sh makes it unreadable to the user
the student's code runs as.
"""
from __future__ import annotations

import argparse
import fnmatch
import json
import sys
import zipfile
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
if str(REPO_ROOT) not in sys.path:  # run as a file: the grader package is two folders up
    sys.path.insert(0, str(REPO_ROOT))
from grader.layout import DATA, datasets_dir  # noqa: E402
from grader.setup_checks import SetupError  # noqa: E402
from grader.testlist import build_manifest  # noqa: E402

KIT_FILES = ["Problem_1", "Problem_2", "Problem_3", "tests/*.py", "tests/*.toml", "tests/problem_1", "tests/problem_2", "tests/problem_3",
             "grader", "requirements.txt", "pyproject.toml"]
# Outputs of the scripts and caches: never shipped (nor data: it goes to datasets/).
EXCLUDE = ["__pycache__", "*.pyc", ".ipynb_checkpoints", ".pytest_cache", "plots", "hog_model",
           "hog_misclass_idx.npy", "retrain_logs", "trained_models", "frozen_actor.pb", "*.npz",
           "datasets", "*.zip", "*.h5", "*.keras"]
TEMPLATES = REPO_ROOT / "grader" / "autograder"


def _excluded(rel: Path) -> bool:
    return any(fnmatch.fnmatch(part, pat) for part in rel.parts for pat in EXCLUDE)


def kit_files(repo: Path = REPO_ROOT) -> list[Path]:
    """Paths (relative to repo) of the repository files the autograder's kit/ holds."""
    found = []
    for entry in KIT_FILES:
        path = repo / entry
        if "*" in entry:
            found += [p.relative_to(repo) for p in sorted(repo.glob(entry)) if p.is_file()]
        elif path.is_file():
            found.append(Path(entry))
        elif path.is_dir():
            found += [p.relative_to(repo) for p in sorted(path.rglob("*"))
                      if p.is_file() and not _excluded(p.relative_to(repo))]
    return found


def _add(archive: zipfile.ZipFile, src: Path, name: str, executable: bool = False) -> None:
    info = zipfile.ZipInfo(name, date_time=(2026, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = ((0o755 if executable else 0o644) | 0o100000) << 16
    archive.writestr(info, src.read_bytes())


def write_autograder(out: Path, datasets: Path | None) -> dict:
    """Write the zip; returns {"files": n, "datasets": n, "tests": n, "points": p}."""
    manifest = build_manifest()        # fails here if the tests do not collect
    out.parent.mkdir(parents=True, exist_ok=True)
    counts = {"files": 0, "datasets": 0, "tests": len(manifest["tests"]),
              "points": sum(t["points"] for t in manifest["tests"])}
    with zipfile.ZipFile(out, "w") as archive:
        _add(archive, TEMPLATES / "setup.sh", "setup.sh", executable=True)
        _add(archive, TEMPLATES / "run_autograder", "run_autograder", executable=True)
        for rel in kit_files():
            _add(archive, REPO_ROOT / rel, f"kit/{rel.as_posix()}")
            counts["files"] += 1
        # The graded-test list, where the grade command looks for it (its name is the tests' digest).
        info = zipfile.ZipInfo(f"kit/build/grading/manifest-{manifest['digest']}.json", date_time=(2026, 1, 1, 0, 0, 0))
        info.external_attr = (0o644 | 0o100000) << 16
        archive.writestr(info, json.dumps(manifest, indent=1), compress_type=zipfile.ZIP_DEFLATED)
        if datasets is not None:
            for sub in sorted({p.split("/")[0] for ps in DATA.values() for p in ps}):
                for path in sorted((datasets / sub).rglob("*")):
                    if path.is_file():
                        _add(archive, path, f"datasets/{path.relative_to(datasets).as_posix()}")
                        counts["datasets"] += 1
    return counts


PROG, NAME = "python -m grader make-autograder", "grader make-autograder"   # usage line, error prefix


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("-o", "--out", default=str(REPO_ROOT / "build" / "autograder.zip"), metavar="FILE",
                        help="zip to write (default build/autograder.zip)")
    parser.add_argument("--datasets", default=None, metavar="DIR",
                        help="folder holding P1_pedestrians/ and P2_cats_and_dogs/ "
                             "(default: $KIT_DATASETS or ../shared/datasets)")
    parser.add_argument("--no-datasets", action="store_true",
                        help="leave the data out (the autograder then refuses to grade: tests only)")
    args = parser.parse_args(argv)
    datasets = None
    if not args.no_datasets:
        datasets = Path(args.datasets) if args.datasets else datasets_dir()
        missing = [rel for ps in DATA.values() for rel in ps if not (datasets / rel).exists()]
        if missing:
            parser.error(f"the data sets are not in {datasets} (missing: {', '.join(missing)}): "
                         "pass --datasets DIR; the autograder must not grade without them")
    try:
        counts = write_autograder(Path(args.out), datasets)
    except SetupError as exc:
        print(f"{NAME}: {exc}", file=sys.stderr)
        return 3
    size = Path(args.out).stat().st_size / 2**20
    print(f"wrote {args.out} ({size:.1f} MB): {counts['files']} kit files, {counts['datasets']} data "
          f"files, {counts['tests']} graded tests worth {counts['points']:g} points")
    if datasets is None:
        print("warning: no data sets in the zip: its setup.sh check fails until they are added")
    return 0


if __name__ == "__main__":
    sys.exit(main())
