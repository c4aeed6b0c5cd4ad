"""Check your work, one handout part at a time, on your own machine.

    python check.py 1.ii      # the checks of Problem 1 (ii)
    python check.py 2         # every part of Problem 2
    python check.py           # every part
    python check.py 1 --given # also the checks of the given code (utils.py, HOG.py, ...)

From inside a Problem folder, `python check.py ii` checks that problem's part (ii). The checks
run your code in this process and say, part by part, passed or failed and why. They are not
your grade: the course staff's tests check more.
"""
import importlib.util
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
# What the checks import (module name: package in requirements.txt).
NEEDED = {"pytest": "pytest", "numpy": "numpy", "tensorflow": "tensorflow-cpu", "keras": "keras",
          "matplotlib": "matplotlib", "gymnasium": "gymnasium", "sklearn": "scikit-learn",
          "skimage": "scikit-image", "PIL": "pillow"}


def main(argv=None, problem=None):
    args = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help") for a in args):
        print(__doc__.strip())
        return 0
    given = "--given" in args
    rest = [a for a in args if a.startswith("-") and a != "--given"]  # passed on to pytest (-x, -v)
    parts = [a for a in args if not a.startswith("-")]
    if problem is not None:  # run from Problem_N: "ii" means "N.ii"
        parts = [p if "." in p or p.isdigit() else f"{problem}.{p}" for p in parts] or [str(problem)]
    folders = sorted({f"tests/problem_{p.split('.')[0]}" for p in parts}) or ["tests"]
    if not all((ROOT / f).is_dir() for f in folders):
        print(f"check.py: no such problem in {' '.join(parts)} (parts look like 1.ii, problems like 1)")
        return 2
    missing = [pkg for mod, pkg in NEEDED.items() if importlib.util.find_spec(mod) is None]
    if missing:
        print(f"check.py: {', '.join(missing)} not installed in this Python ({sys.executable}): "
              "activate the kit's environment, or run `python -m pip install -r requirements.txt`")
        return 2
    os.environ["KIT_SELF_CHECK"] = "1"
    os.chdir(ROOT)
    import pytest
    options = [f"--part={p}" for p in parts] + (["--given"] if given else [])
    if not parts and not given:
        options = [f"--part={n}" for n in (1, 2, 3)]
    code = pytest.main([*folders, "-q", "--no-header", "-rN", "--tb=no", "-p", "no:cacheprovider", *options, *rest])
    # No check for the parts asked for (pytest's 5): the summary said how to check them instead.
    return 0 if code == pytest.ExitCode.NO_TESTS_COLLECTED and parts else code


if __name__ == "__main__":
    sys.exit(main())
