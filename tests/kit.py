"""How the self-checks reach your code: they import your Problem files and call them here, in
this process, one handout part at a time.

    import kit
    svm_tf = kit.load(1, "svm_tf")                   # your Problem_1/svm_tf.py (imported on first use)
    value = kit.part("1.ii").call(probes_p1.loss_value, ...)   # a probe calls your code

    @pytest.mark.part("1.ii")
    def test_loss():
        with kit.explain("Problem 1 (ii): loss must be the mean hinge loss plus lam * ||W||^2."):
            ...

A probe (tests/problem_N/probes_pN.py) builds the inputs, calls your function and returns what
it returned; the test decides. Inside a probe: kit.module("svm_tf"), kit.patch(obj, name,
value), kit.workdir(), kit.PART.
"""
from __future__ import annotations

import atexit
import contextlib
import hashlib
import io
import os
import random
import shutil
import subprocess
import sys
import tempfile
import traceback
from pathlib import Path

import pytest

import kitcore  # tests/kitcore.py: file tables, part labels and hints, shared with the course's grading


REPO_ROOT = Path(__file__).resolve().parents[1]
DATA_PLACES = kitcore.DATA_PLACES

PART = None      # the part whose probe is running ("1.ii")
_modules = {}    # (problem, name) -> module, or the error text of a file that does not import
_patches = []


def kit_root() -> Path:
    return REPO_ROOT


def datasets_dir() -> Path:
    """$KIT_DATASETS where set (a folder holding P1_pedestrians/, P2_cats_and_dogs/)."""
    return kitcore.datasets_dir(REPO_ROOT)


# ---- your files ----------------------------------------------------------------------------

def _problem_files(problem: int) -> dict:
    folder = REPO_ROOT / f"Problem_{problem}"
    return {p.stem: p for p in folder.glob("*.py")}


def _import(problem: int, name: str):
    """Problem_<problem>/<name>.py as a module; its `from utils import ...` gets this problem's
    files (so Problem_1/utils.py and Problem_2/utils.py never collide)."""
    key = (problem, name)
    if key in _modules:
        return _modules[key]
    files = _problem_files(problem)
    if name not in files:
        raise FileNotFoundError(f"Problem_{problem}/{name}.py is missing")
    text = files[name].read_text(encoding="utf-8-sig", errors="replace")
    siblings = {s: _import(problem, s) for s in kitcore.imports(text, set(files) - {name})}
    broken = [m for m in siblings.values() if isinstance(m, str)]
    if broken:
        _modules[key] = broken[0]
        return broken[0]
    try:  # dataclasses, pickling and tf.function look the module up in sys.modules: it stays there
        _modules[key] = kitcore.exec_file(f"p{problem}_{name.replace('-', '_')}", files[name], siblings)
    except BaseException as exc:  # SystemExit too: this file fails its checks, the others go on
        _modules[key] = (f"Could not import Problem_{problem}/{name}.py: {type(exc).__name__}: {exc}\n"
                         + "".join(_your_frames(exc.__traceback__)))
    return _modules[key]


class _Lazy(kitcore.LazyModule):
    """A Problem file, imported on first use."""

    __slots__ = ("_where",)

    def __init__(self, problem, name):
        object.__setattr__(self, "_where", (problem, name))

    def _module(self):
        module = _import(*object.__getattribute__(self, "_where"))
        if isinstance(module, str):
            pytest.fail(module, pytrace=False)
        return module

    @property
    def __dict__(self):  # monkeypatch restores attributes through it
        return self._module().__dict__


def load(problem: int, name: str):
    """Your Problem_<problem>/<name>.py (imported on first use)."""
    return _Lazy(problem, name)


def module(name: str, whole: bool = False):
    """Inside a probe: the file `name` of the running part's problem."""
    problem = int(PART.partition(".")[0])
    result = _import(problem, name)
    if isinstance(result, str):
        raise ImportError(result)
    return result


def patch(obj, name: str, value) -> None:
    """Inside a probe: obj.name = value until the call ends (like monkeypatch.setattr)."""
    _patches.append((obj, name, getattr(obj, name, _patches)))  # _patches: "had none"
    setattr(obj, name, value)


def _plain(value):
    """What a probe returned, tensors as numpy arrays."""
    if isinstance(value, (list, tuple)):
        return type(value)(_plain(v) for v in value)
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if hasattr(value, "numpy") and callable(value.numpy) and not hasattr(value, "__array_interface__"):
        return value.numpy()
    return value


class PartFailed(Exception):
    """A probe could not finish (kept for the checks that tell it from an error of yours)."""


# Here your code's own errors reach the checks as they are.
SubmissionRaised = Exception


class Part:
    """Calls into your code for one handout part."""

    def __init__(self, label: str):
        self.label = label
        self.printed = ""   # what your code printed during the last call
        self._dir = None
        self._dirs = 0

    @property
    def dir(self) -> Path:
        if self._dir is None:
            self._dir = Path(tempfile.mkdtemp(prefix=f"check-{self.label}-"))
            atexit.register(shutil.rmtree, self._dir, True)   # no litter in the temp folder
        return self._dir

    def new_dir(self, name: str = "data") -> Path:
        self._dirs += 1
        path = self.dir / f"{name}-{self._dirs}"
        path.mkdir(parents=True)
        return path

    def call(self, probe, *args, **kwargs):
        global PART
        PART, out, cwd = self.label, io.StringIO(), os.getcwd()
        _reseed()
        try:
            os.chdir(self.dir)
            with contextlib.redirect_stdout(out):
                return _plain(probe(*args, **kwargs))
        finally:
            os.chdir(cwd)
            self.printed = out.getvalue()
            while _patches:
                obj, name, old = _patches.pop()
                if old is _patches:
                    delattr(obj, name)
                else:
                    setattr(obj, name, old)
            PART = None


_parts = {}


def part(label: str) -> Part:
    """The calls of one handout part ("1.ii") into your code."""
    if label not in _parts:
        _parts[label] = Part(label)
    return _parts[label]


def hidden_seed(name: str) -> int:
    """The seed of a check's inputs. Here, in your self-check, a fixed one per name (the same
    run to run); the grader draws its own per grading, which your code never sees."""
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:16], "big")


def hidden_rng(name: str):
    import numpy as np
    return np.random.default_rng(hidden_seed(name))


def workdir() -> Path:
    """Inside a probe: the running part's own folder (the probe's current folder)."""
    return part(PART).dir


def _reseed():
    random.seed(0)
    if "numpy" in sys.modules:
        sys.modules["numpy"].random.seed(0)
    if "keras" in sys.modules:
        sys.modules["keras"].utils.set_random_seed(0)


# ---- messages ------------------------------------------------------------------------------

def _your_frames(tb) -> list[str]:
    """The traceback lines in the Problem folders' files (your code and the given code)."""
    out = []
    for frame in traceback.extract_tb(tb):
        path = Path(frame.filename)
        if path.parent.name.startswith("Problem_") and path.parent.parent == REPO_ROOT:
            out.append(f"  {path.parent.name}/{path.name}, line {frame.lineno}, in {frame.name}\n"
                       + (f"    {frame.line}\n" if frame.line else ""))
    return out


def failure_text(exc: BaseException, sentence=None) -> str:
    """A failure as the check reports it: what the part must do, what your code did, where."""
    if isinstance(exc, AssertionError):
        what = str(exc).split("\nassert ")[0].strip() or "a check failed"
    elif isinstance(exc, pytest.fail.Exception):
        what = str(getattr(exc, "msg", exc)).strip()
    else:
        what = f"raised {type(exc).__name__}: {kitcore.clean_message(str(exc))}"
    lines = [sentence, f"What your code did: {what}"] if sentence else [what]
    hint = kitcore.hint_for(kitcore.error_chain(exc))
    if hint:
        lines.append(hint)
    frames = _your_frames(exc.__traceback__)
    if frames:
        lines.append("Where (most recent call last):\n" + "".join(frames).rstrip())
    return kitcore.short_lines("\n".join(lines))  # a dump of values is summarised


class ExplainedFailure(pytest.fail.Exception):
    def __init__(self, text: str, sentence: str):
        super().__init__(text, pytrace=False)
        self.sentence = sentence


@contextlib.contextmanager
def explain(sentence: str):
    """A failure inside reports `sentence` (what the part must do) first, then what happened."""
    try:
        yield
    except (ExplainedFailure, pytest.skip.Exception, KeyboardInterrupt):
        raise
    except (Exception, SystemExit, pytest.fail.Exception) as exc:
        raise ExplainedFailure(failure_text(exc, sentence), sentence) from None


# ---- data and whole scripts ----------------------------------------------------------------

def shared_dataset(*parts: str) -> Path:
    """A course data set where the handout puts it (Problem_1/pedestrian_dataset.npz,
    Problem_2/datasets/), or under $KIT_DATASETS; else the check is skipped saying where to put it."""
    for path in (REPO_ROOT.joinpath(DATA_PLACES.get(parts[0], parts[0]), *parts[1:]),
                 datasets_dir().joinpath(*parts)):
        if path.exists():
            return path
    place = REPO_ROOT.joinpath(DATA_PLACES.get(parts[0], parts[0]), *parts[1:]).relative_to(REPO_ROOT)
    pytest.skip(f"this check needs the course data set: put it at {place.as_posix()} "
                "(see the handout's data link)")


def make_problem_dir(tmp_path: Path, problem: int) -> Path:
    """A runnable copy of Problem_<problem> in tmp_path (scripts write ../plots inside it)."""
    dst = Path(tmp_path) / f"Problem_{problem}"
    dst.mkdir(parents=True, exist_ok=True)
    for f in (REPO_ROOT / f"Problem_{problem}").iterdir():
        if f.is_file() and f.suffix in {".py", ".ipynb"}:
            shutil.copy2(f, dst / f.name)
    return dst


def script_env() -> dict:
    """A headless machine's environment: plots to files, no window for the cart-pole."""
    env = dict(os.environ, MPLBACKEND="Agg", TF_CPP_MIN_LOG_LEVEL="2", PYTHONUNBUFFERED="1",
               SDL_VIDEODRIVER="dummy")
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    return env


def run_script(cwd: Path, args: list, timeout: float = 600) -> subprocess.CompletedProcess:
    """`python <args>` in cwd, as you would run it; a hang fails the check with what it printed."""
    try:
        return subprocess.run([sys.executable, *map(str, args)], cwd=cwd, env=script_env(),
                              capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        out = exc.stdout.decode("utf-8", "replace") if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        pytest.fail(f"`python {' '.join(map(str, args))}` did not finish in {timeout} s; "
                    f"last output:\n{out[-3000:]}", pytrace=False)
