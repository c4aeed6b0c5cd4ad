"""Grading harness: load a problem's modules from the kit root under test.

Graded files (the ones students edit) come from the kit root given on the pytest
command line (``--kit-root``, default: this repository); given files (HOG.py,
utils.py, ...) always come from this repository, so a submission cannot break
grading by editing them.  Each problem's modules are loaded under their own
names, so Problem_1/utils.py and Problem_2/utils.py never collide.

    from kit import load
    svm_tf = load(1, "svm_tf")            # the submission's svm_tf.py
    ref = load(1, "svm_tf", source="ref")  # the reference, for the other parts
"""
from __future__ import annotations

import ast
import importlib.util
import os
import shutil
import subprocess
import sys
import traceback
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
KIT_ROOT = REPO_ROOT  # replaced by conftest.py from --kit-root

# Files students fill in; everything else in a Problem folder is given code.
GRADED = {1: {"svm_tf"}, 2: {"retrain", "classify", "detect"}, 3: {"A2C"}}
GIVEN = {1: {"utils", "HOG"}, 2: {"utils"}, 3: {"cartpole-test"}}

_cache: dict[tuple, object] = {}


def set_kit_root(path) -> None:
    global KIT_ROOT
    KIT_ROOT = Path(path).resolve()


def datasets_dir() -> Path:
    """Where the real data sets live: ../shared/datasets beside the repository."""
    env = os.environ.get("KIT_DATASETS")
    return Path(env) if env else REPO_ROOT.parent / "shared" / "datasets"


def shared_dataset(*parts: str) -> Path:
    """Path of a real data set under ../shared/datasets, or skip the test saying so."""
    path = datasets_dir().joinpath(*parts)
    if not path.exists():
        pytest.skip(
            f"real data not found at {path}: this test needs the course data set "
            "(../shared/datasets beside the repository, or set KIT_DATASETS)"
        )
    return path


def _root_for(problem: int, name: str, source: str) -> Path:
    if source == "ref":
        return REPO_ROOT
    if source == "kit":
        return KIT_ROOT
    if source != "auto":
        raise ValueError(f"source must be 'auto', 'kit' or 'ref', not {source!r}")
    return KIT_ROOT if name in GRADED[problem] else REPO_ROOT


def _sibling_imports(path: Path, problem: int) -> list[str]:
    """Names of this problem's own modules that a file imports (anywhere in it)."""
    siblings = GRADED[problem] | GIVEN[problem]
    try:
        tree = ast.parse(path.read_text(encoding="utf-8"))
    except SyntaxError:
        return []  # the import below reports the syntax error itself
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name.split(".")[0] for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module.split(".")[0]]
        else:
            continue
        found += [n for n in names if n in siblings and n not in found]
    return found


class LazyModule:
    """Stands for a kit module and imports it on first use, inside the test that uses it.

    Test files say `svm_tf = load(1, "svm_tf")` at module level; a submission that does not
    import (or hangs importing) then fails the tests that use it, not the collection of the
    whole run. Attribute reads and writes (monkeypatch.setattr) go to the real module.
    """

    __slots__ = ("_spec",)

    def __init__(self, problem, name, source):
        object.__setattr__(self, "_spec", (problem, name, source))

    @property
    def __dict__(self):
        # monkeypatch reads target.__dict__ to restore attributes: give it the module's.
        module = _cache.get(_cache_key(*object.__getattribute__(self, "_spec")))
        return module.__dict__ if module is not None and not isinstance(module, str) else {}

    def _module(self):
        return _load_now(*object.__getattribute__(self, "_spec"))

    def __getattr__(self, attr):
        # pytest's collection probes every module-level object for markers and dunders:
        # those probes must not import the submission.
        if attr.startswith("_") or attr == "pytestmark":
            raise AttributeError(attr)
        return getattr(self._module(), attr)

    def __setattr__(self, attr, value):
        setattr(self._module(), attr, value)

    def __delattr__(self, attr):
        delattr(self._module(), attr)

    def __dir__(self):
        return dir(self._module())

    def __repr__(self):
        problem, name, source = object.__getattribute__(self, "_spec")
        return f"<kit module Problem_{problem}/{name}.py ({source})>"


def load(problem: int, name: str, source: str = "auto"):
    """Problem_<problem>/<name>.py from the kit root (graded) or the repository (given).

    source: "auto" (graded files from the kit root, given files from the repository),
    "kit" or "ref" (this repository: the reference solution). The import happens on
    first use; a file that does not import fails the using test with a readable message.
    """
    _root_for(problem, name, source)  # check the arguments now
    return LazyModule(problem, name, source)


def _cache_key(problem: int, name: str, source: str) -> tuple:
    return problem, name, str(_root_for(problem, name, source))


def _load_now(problem: int, name: str, source: str):
    key = _cache_key(problem, name, source)
    if key not in _cache:
        _cache[key] = _import(problem, name, Path(key[2]), source)
    result = _cache[key]
    if isinstance(result, str):
        pytest.fail(result, pytrace=False)
    return result


def _import(problem: int, name: str, root: Path, source: str):
    path = root / f"Problem_{problem}" / f"{name}.py"
    if not path.is_file():
        return f"Problem_{problem}/{name}.py not found under {root}"
    # Sibling imports (`from utils import ...`) must see this problem's modules:
    # given ones from the repository, graded ones from the same root as the importer.
    siblings = {}
    for sib in _sibling_imports(path, problem):
        if sib == name:
            continue
        mod = _load_now(problem, sib, "auto" if sib in GIVEN[problem] else source)
        siblings[sib] = mod
    tag = "ref" if root == REPO_ROOT else "kit"
    modname = f"p{problem}_{name.replace('-', '_')}_{tag}"
    saved = {s: sys.modules.get(s) for s in siblings}
    sys.modules.update(siblings)
    try:
        spec = importlib.util.spec_from_file_location(modname, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[modname] = module
        spec.loader.exec_module(module)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # a broken or hanging submission fails only its own tests
        sys.modules.pop(modname, None)
        tb = "".join(traceback.format_exception(exc, limit=-3))
        return f"Could not import {path}:\n{tb}"
    finally:
        for s, old in saved.items():
            if old is None:
                sys.modules.pop(s, None)
            else:
                sys.modules[s] = old
    return module


def load_tool(name: str):
    """Import tools/<name>.py of this repository (the instructor tools)."""
    key = ("tools", name)
    if key not in _cache:
        spec = importlib.util.spec_from_file_location(f"kit_tool_{name}", REPO_ROOT / "tools" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
        _cache[key] = module
    return _cache[key]


def make_problem_dir(tmp_path: Path, problem: int) -> Path:
    """A runnable copy of Problem_<problem> in tmp_path: given files from the repository,
    graded files from the kit root. Scripts write ../plots etc. inside tmp_path."""
    dst = Path(tmp_path) / f"Problem_{problem}"
    dst.mkdir(parents=True, exist_ok=True)
    src = REPO_ROOT / f"Problem_{problem}"
    for f in src.iterdir():
        if f.is_file() and f.suffix in {".py", ".ipynb"}:
            shutil.copy2(f, dst / f.name)
    for name in GRADED[problem]:
        shutil.copy2(KIT_ROOT / f"Problem_{problem}" / f"{name}.py", dst / f"{name}.py")
    return dst


def script_env() -> dict:
    env = dict(os.environ)
    env.update(MPLBACKEND="Agg", TF_CPP_MIN_LOG_LEVEL="2", PYTHONUNBUFFERED="1",
               SDL_VIDEODRIVER="dummy")
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    return env


def run_script(cwd: Path, args: list[str], timeout: float = 600) -> subprocess.CompletedProcess:
    """Run `python <args>` in cwd as a student would; a hang fails the test with what it printed."""
    try:
        return subprocess.run([sys.executable, *map(str, args)], cwd=cwd, env=script_env(),
                              capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        out = (exc.stdout or b"")[-3000:]
        pytest.fail(f"`python {' '.join(map(str, args))}` did not finish in {timeout} s; "
                    f"last output:\n{out}", pytrace=False)
