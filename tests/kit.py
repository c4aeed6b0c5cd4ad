"""Grading harness: load a problem's modules from the kit root under test.

Graded files (the ones students edit) come from the kit root given on the pytest
command line (``--kit-root``, default: this repository); given files (HOG.py,
utils.py, ...) always come from this repository, so a submission cannot break
grading by editing them.  Each problem's modules are loaded under their own
names, so Problem_1/utils.py and Problem_2/utils.py never collide.

    from kit import load, load_part, explain
    svm_tf = load(1, "svm_tf")                 # the submission's svm_tf.py as it is
    ref = load(1, "svm_tf", source="ref")      # the reference
    part = load_part(1, "svm_tf", "1.ii")      # the submission's regions of part 1.ii,
                                               # the reference's regions of every other part

    @pytest.mark.part("1.ii", points=2)
    def test_call():
        with explain("Problem 1 (ii): SVM.call(x, is_prediction=False) must return xW - b."):
            ...

A pointed test of part k uses load_part(..., k): it then fails only when part k is wrong,
whatever the submission's other regions hold.
"""
from __future__ import annotations

import ast
import atexit
import contextlib
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tempfile
import traceback
from pathlib import Path

import pytest

import sandbox

REPO_ROOT = Path(__file__).resolve().parents[1]
KIT_ROOT = REPO_ROOT  # replaced by conftest.py from --kit-root

# Files students fill in; everything else in a Problem folder is given code.
GRADED = {1: {"svm_tf"}, 2: {"retrain", "classify", "detect"}, 3: {"A2C"}}
GIVEN = {1: {"utils", "HOG"}, 2: {"utils"}, 3: {"cartpole-test"}}

_cache: dict[tuple, object] = {}
# One-off remarks for the grader (e.g. "regions could not be matched"): conftest prints them once.
NOTES: dict[str, str] = {}
# Spliced files written by load_part: path -> (name shown to students, origin of each line).
_SPLICED: dict[str, tuple[str, list]] = {}
_splice_dir: Path | None = None
# tools/gate.py sets ACCESS_LOG to a set to learn which submission code each test uses:
# entries (problem, name, part) for load_part modules, (problem, name, None) for the whole file.
ACCESS_LOG: set | None = None
_DEPS: dict[tuple, set] = {}  # such an entry -> the entries of the graded files it imports


def _log_access(problem, name, source, part=None):
    if ACCESS_LOG is None or name not in GRADED[problem] or source == "ref":
        return
    todo = [(problem, name, part)]
    while todo:
        entry = todo.pop()
        if entry not in ACCESS_LOG:
            ACCESS_LOG.add(entry)
            todo += _DEPS.get(entry, ())
# conftest sets this to the node id of a running pointed test (part / e2e marker): the submission's
# graded files may then be used only through kit.worker. (The reference, source="ref", is fine.)
POINTED_TEST: str | None = None
FULL_TRACE = bool(os.environ.get("KIT_FULL_TRACE"))  # conftest: --kit-full-trace


def set_kit_root(path) -> None:
    global KIT_ROOT
    KIT_ROOT = Path(path).resolve()


def datasets_dir() -> Path:
    """Where the real data sets live: ../shared/datasets beside the repository."""
    env = os.environ.get("KIT_DATASETS")
    return Path(env) if env else REPO_ROOT.parent / "shared" / "datasets"


# Where a student puts each data set in the kit (the handout's places), by shared folder name.
KIT_DATA_PLACES = {"P1_pedestrians": "Problem_1", "P2_cats_and_dogs": "Problem_2/datasets"}


def shared_dataset(*parts: str) -> Path:
    """Path of a real data set: ../shared/datasets (or $KIT_DATASETS), else where the handout
    puts it in the kit (Problem_1/pedestrian_dataset.npz, Problem_2/datasets/); or skip saying so."""
    path = datasets_dir().joinpath(*parts)
    if path.exists():
        return path
    place = KIT_DATA_PLACES.get(parts[0]) if parts else None
    in_kit = REPO_ROOT.joinpath(place, *parts[1:]) if place else None
    if in_kit is not None and in_kit.exists():
        return in_kit
    if in_kit is not None and not datasets_dir().exists():  # the student kit: no ../shared
        pytest.skip(f"this test needs the course data set: put it at "
                    f"{in_kit.relative_to(REPO_ROOT).as_posix()}"
                    f"{'/' if not parts[1:] else ''} (see the handout's data link)")
    pytest.skip(f"real data not found at {path}: this test needs the course data set "
                "(../shared/datasets beside the repository, or set KIT_DATASETS)")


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

    def __init__(self, problem, name, source, part=None):
        object.__setattr__(self, "_spec", (problem, name, source, part))

    @property
    def __dict__(self):
        # monkeypatch reads target.__dict__ to restore attributes: give it the module's.
        module = _cache.get(_cache_key(*object.__getattribute__(self, "_spec")))
        return module.__dict__ if module is not None and not isinstance(module, str) else {}

    def _module(self):
        spec = object.__getattribute__(self, "_spec")
        problem, name, source, part = spec
        if POINTED_TEST and name in GRADED[problem] and source != "ref":
            pytest.fail(f"harness error in {POINTED_TEST}: a pointed test must run the submission's "
                        f"Problem_{problem}/{name}.py in a worker (kit.worker), never in the test "
                        "process", pytrace=False)
        _log_access(*spec)
        return _load_now(*spec)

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
        problem, name, source, part = object.__getattribute__(self, "_spec")
        what = f"part {part}" if part else source
        return f"<kit module Problem_{problem}/{name}.py ({what})>"


def load(problem: int, name: str, source: str = "auto"):
    """Problem_<problem>/<name>.py from the kit root (graded) or the repository (given).

    source: "auto" (graded files from the kit root, given files from the repository),
    "kit" or "ref" (this repository: the reference solution). The import happens on
    first use; a file that does not import fails the using test with a readable message.
    """
    _root_for(problem, name, source)  # check the arguments now
    return LazyModule(problem, name, source)


def load_part(problem: int, name: str, part: str):
    """Problem_<problem>/<name>.py with the submission's regions of `part` ("1.ii") and the
    reference's regions of every other part; code outside the regions is the submission's.

    Lazy like load(). Graded files the module imports are spliced the same way. Where the
    submission's region markers do not match the reference's (deleted or moved markers), the
    whole submission file is used and the run's notes say so once.
    """
    if not re.fullmatch(rf"{problem}\.[ivxlc]+", str(part)):
        raise ValueError(f"part must look like '{problem}.ii' for Problem {problem}, not {part!r}")
    if name not in GRADED[problem]:
        return load(problem, name)
    return LazyModule(problem, name, "kit", part)


def part_label(part: str) -> str:
    """'1.ii' -> 'Problem 1 (ii)', the label the regions carry."""
    problem, _, roman = part.partition(".")
    return f"Problem {problem} ({roman})"


def _cache_key(problem: int, name: str, source: str, part=None) -> tuple:
    key = (problem, name, str(_root_for(problem, name, source)))
    return key + (part,) if part and name in GRADED[problem] else key


def _load_now(problem: int, name: str, source: str, part=None):
    key = _cache_key(problem, name, source, part)
    if key not in _cache:
        if len(key) == 4:
            _cache[key] = _import_part(problem, name, part)
        else:
            root = Path(key[2])
            tag = "ref" if root == REPO_ROOT else "kit"
            _cache[key] = _import(problem, name, root / f"Problem_{problem}" / f"{name}.py",
                                  f"p{problem}_{name.replace('-', '_')}_{tag}", source)
    result = _cache[key]
    if isinstance(result, str):
        pytest.fail(result, pytrace=False)
    return result


def _import_part(problem: int, name: str, part: str):
    rel = f"Problem_{problem}/{name}.py"
    sub_path = KIT_ROOT / rel
    if not sub_path.is_file():
        return f"{rel} is missing from the kit under test ({KIT_ROOT}): hand in your {rel}"
    sub_text = sub_path.read_text(encoding="utf-8", errors="replace")
    text, origin = splice_for_part(problem, name, part, sub_text)
    if origin is None or text == sub_text:  # nothing to splice, or the whole file (noted)
        return _load_now(problem, name, "kit")
    path = _splice_root() / f"{len(_SPLICED)}-{part}" / rel  # one folder per spliced file
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    _SPLICED[str(path)] = (rel, origin)
    modname = f"p{problem}_{name.replace('-', '_')}_part{part.replace('.', '_')}"
    return _import(problem, name, path, modname, "kit", part, file_as=sub_path)


def splice_for_part(problem: int, name: str, part: str, sub_text: str):
    """(text, origin) of a graded file for the worker of `part`: the submission's regions of the
    part and the reference's other regions (origin as splice() gives it; None: the submission's
    own lines). Where that cannot be done, the whole submission (the run's notes say why)."""
    rel = f"Problem_{problem}/{name}.py"
    ref_path = REPO_ROOT / rel
    ref_text = ref_path.read_text(encoding="utf-8") if ref_path.is_file() else None
    if KIT_ROOT == REPO_ROOT or sub_text == ref_text:
        return sub_text, None
    if ref_text is None or not (REPO_ROOT / "tools" / "make_starter.py").is_file():
        why = "this kit has no reference solution to take the other parts from"
    else:
        try:
            return splice(sub_text, ref_text, part, rel)
        except SpliceError as exc:
            why = str(exc)
    NOTES.setdefault(rel, f"{rel}: {why}; every part of this file is graded with the "
                          "whole submitted file (a mistake in one part may fail another).")
    return sub_text, None


def worker(part: str):
    """The worker process of handout part `part` ("1.ii") for the kit root under test: the only
    place submission code runs in a pointed test (tests/workers.py)."""
    if not re.fullmatch(r"[123]\.[ivxlc]+", str(part)):
        raise ValueError(f"part must look like '1.ii', not {part!r}")
    import workers
    return workers.worker(part)


def __getattr__(name):
    if name in ("SubmissionRaised", "WorkerFailed"):
        import workers
        return getattr(workers, name)
    raise AttributeError(f"module 'kit' has no attribute {name!r}")


POINTS_FILE = Path(__file__).with_name("points.toml")


def load_points_table(path=POINTS_FILE) -> dict:
    """tests/points.toml as a dict ({"e2e": {"1.ix": 0, ...}, "time_limits": {...}})."""
    path = Path(path)
    if not path.is_file():
        return {}
    text = path.read_text(encoding="utf-8")
    try:
        import tomllib  # Python 3.11+
    except ImportError:  # Python 3.10: the file is simple enough to read line by line
        table, current = {}, None
        for raw in text.splitlines():
            line = raw.split("#", 1)[0].strip()
            if line.startswith("[") and line.endswith("]"):
                current = table.setdefault(line[1:-1].strip(), {})
            elif "=" in line and current is not None:
                key, _, value = line.partition("=")
                current[key.strip().strip('"')] = float(value)
        return table
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise pytest.UsageError(f"{path}: not valid TOML ({exc})") from None


def load_points_e2e() -> list[str]:
    """Labels of the end-to-end checks (tests/points.toml [e2e])."""
    return list(load_points_table().get("e2e", {}))


def _splice_root() -> Path:
    global _splice_dir
    if _splice_dir is None:
        _splice_dir = Path(tempfile.mkdtemp(prefix="kit-parts-"))
        atexit.register(shutil.rmtree, _splice_dir, True)
    return _splice_dir


class SpliceError(ValueError):
    pass


def _marker_regions(text: str, filename: str) -> list:
    """The regions of a file by their markers and labels alone (for a file that does not parse)."""
    ms = load_tool("make_starter")
    regions, start, lines = [], None, text.splitlines()
    for i, line in enumerate(lines):
        s = line.strip()
        if s == ms.START and start is None:
            start = i
        elif s == ms.END and start is not None:
            label = next((m.group(1) for m in map(ms.LABEL_RE.match, lines[start + 1:i]) if m), None)
            indent = lines[start][: len(lines[start]) - len(lines[start].lstrip())]
            regions.append(ms.Region(start, i, indent, label, None))
            start = None
    return regions


def splice(sub_text: str, ref_text: str, part: str, filename: str = "<file>"):
    """The submission's text with every region not labelled `part` replaced by the reference's.

    Regions are matched in order by label (and by enclosing function where the submission
    parses). Returns (text, origin): origin[i] is the submission's 1-based line number of
    spliced line i + 1, or the label of the reference region it came from.
    """
    ms = load_tool("make_starter")
    ref_regions = ms.find_regions(ref_text, filename)
    try:
        sub_regions = ms.find_regions(sub_text, filename)
    except SyntaxError:  # a syntax error in some region: markers and labels still match
        sub_regions = _marker_regions(sub_text, filename)
    except ms.RegionError as exc:
        raise SpliceError(f"its region markers are broken ({exc})") from None
    want = [(r.label, r.where) for r in ref_regions]
    got = [(r.label, r.where) for r in sub_regions]
    if len(want) != len(got) or any(w[0] != g[0] or (g[1] is not None and w[1] != g[1])
                                    for w, g in zip(want, got)):
        def show(rs):
            return ", ".join(f"{label} in {where}" for label, where in rs) or "none"
        raise SpliceError(f"its regions ({show(got)}) do not match the handout's ({show(want)})")
    label = part_label(part)
    sub_lines, ref_lines = sub_text.splitlines(), ref_text.splitlines()
    out, origin, pos = [], [], 0
    for s, r in zip(sub_regions, ref_regions):
        out += sub_lines[pos:s.start]
        origin += range(pos + 1, s.start + 1)
        if s.label == label:
            out += sub_lines[s.start:s.end + 1]
            origin += range(s.start + 1, s.end + 2)
        else:
            for line in ref_lines[r.start:r.end + 1]:  # re-indent to the submission's indent
                out.append(s.indent + line[len(r.indent):] if line.startswith(r.indent) else line)
                origin.append(r.label)
        pos = s.end + 1
    out += sub_lines[pos:]
    origin += range(pos + 1, len(sub_lines) + 1)
    return "\n".join(out) + ("\n" if sub_text.endswith("\n") else ""), origin


def _import(problem: int, name: str, path: Path, modname: str, source: str, part=None, file_as=None):
    if not path.is_file():
        return (f"Problem_{problem}/{name}.py is missing from the kit under test ({path.parents[1]}): "
                f"hand in your Problem_{problem}/{name}.py")
    # Sibling imports (`from utils import ...`) must see this problem's modules:
    # given ones from the repository, graded ones from the same root as the importer
    # (spliced for the same part where the importer is).
    siblings = {}
    for sib in _sibling_imports(path, problem):
        if sib == name:
            continue
        if sib in GRADED[problem]:
            _DEPS.setdefault((problem, name, part), set()).add((problem, sib, part))
        mod = _load_now(problem, sib, "auto" if sib in GIVEN[problem] else source, part)
        siblings[sib] = mod
    saved = {s: sys.modules.get(s) for s in siblings}
    sys.modules.update(siblings)
    try:
        spec = importlib.util.spec_from_file_location(modname, path)
        module = importlib.util.module_from_spec(spec)
        if file_as is not None:
            module.__file__ = str(file_as)  # paths relative to the file point into the kit root
        sys.modules[modname] = module
        spec.loader.exec_module(module)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # a broken or hanging submission fails only its own tests
        sys.modules.pop(modname, None)
        shown = _shown_path(path)
        if isinstance(exc, SyntaxError):
            where = f"  {shown}, line {_submission_line(path, exc.lineno)}\n    {(exc.text or '').strip()}\n"
        else:
            where = "".join(student_frames(exc.__traceback__)) or "".join(
                traceback.format_exception(exc, limit=-3))
        return f"Could not import {shown}: {type(exc).__name__}: {exc.args[0] if exc.args else exc}\n{where}"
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


_PROBLEM_DIRS: list[Path] = []  # folders make_problem_dir made: scripts may write in them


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
        _log_access(problem, name, "kit")
        path = KIT_ROOT / f"Problem_{problem}" / f"{name}.py"
        if not path.is_file():
            pytest.fail(f"Problem_{problem}/{name}.py is missing from the kit under test ({KIT_ROOT}): "
                        f"hand in your Problem_{problem}/{name}.py", pytrace=False)
        shutil.copy2(path, dst / f"{name}.py")
    _PROBLEM_DIRS.append(Path(tmp_path).resolve())
    return dst


def script_env() -> dict:
    env = dict(os.environ)
    env.update(MPLBACKEND="Agg", TF_CPP_MIN_LOG_LEVEL="2", PYTHONUNBUFFERED="1",
               SDL_VIDEODRIVER="dummy")
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    return env


SCRIPT_OUTPUT_LIMIT = 1 << 20  # characters of a script's stdout / stderr kept


def _writable_roots(cwd: Path, args) -> list[Path]:
    """Where a script may write: its cwd and the make_problem_dir folders it runs in."""
    cwd = Path(cwd).resolve()
    paths = [cwd] + [(cwd / str(a)).resolve() for a in args if not str(a).startswith("-")]
    roots = {cwd}
    for d in _PROBLEM_DIRS:
        if any(p == d or p.is_relative_to(d) or d.is_relative_to(p) for p in paths):
            roots.add(d)
    return sorted(roots)


def run_script(cwd: Path, args: list[str], timeout: float = 600) -> subprocess.CompletedProcess:
    """Run `python <args>` in cwd as a student would, in the sandbox: as the unprivileged user
    where the grader is root, with the guard (tests/sandbox.py) and resource limits. A hang fails
    the test with what it printed."""
    import workers
    cwd = Path(cwd).resolve()
    if workers.MODE == "inprocess":  # Windows: no sandbox, no limits (a student's own checks)
        try:
            return subprocess.run([sys.executable, *map(str, args)], cwd=cwd, env=script_env(),
                                  capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired as exc:
            out = exc.stdout.decode("utf-8", "replace") if isinstance(exc.stdout, bytes) else (exc.stdout or "")
            pytest.fail(f"`python {' '.join(map(str, args))}` did not finish in {timeout} s; "
                        f"last output:\n{out[-3000:]}", pytrace=False)
    roots = _writable_roots(cwd, args)
    user = workers.sandbox_user()
    import secrets
    home = workers._root() / f"script-{secrets.token_hex(8)}"  # HOME, TMPDIR: not in the kit
    home.mkdir(mode=0o700)
    if user is not None:
        os.chown(home, user.pw_uid, user.pw_gid)
    opened = []  # folders made passable for the script: closed again after it
    if user is not None:  # the script's folders become the worker user's; the way to them passable
        for root in roots:
            workers.own_tree(root, user)
            for parent in root.parents:
                mode = parent.stat().st_mode
                if not mode & 0o001:
                    os.chmod(parent, mode | 0o001)
                    opened.append((parent, mode))
    policy = workers._root() / f"script-policy-{len(_PROBLEM_DIRS)}-{os.getpid()}-{id(args)}.json"
    import json
    problem = next((int(p.name[8:]) for p in [cwd, *cwd.parents, *(Path(str(a)) for a in args[:1])]
                    if re.fullmatch(r"Problem_[123]", p.name)), 0)
    for a in args[:1]:
        m = re.search(r"Problem_([123])", str(a))
        problem = problem or (int(m.group(1)) if m else 0)
    policy.write_text(json.dumps({"problem": problem, "deny_read": workers._deny_read(), "allow_read": workers._allow_read(),
                                  "allow_write": [str(r) for r in roots] + [str(home)]}))
    os.chmod(policy, 0o644)
    env = workers._env(home)
    env["PYTHONUNBUFFERED"] = "1"
    cmd = [sys.executable, "-I", "-B", str(workers._root() / "runtime" / "sandbox.py"), "--script",
           str(policy), *map(str, args)]
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True,
                            preexec_fn=workers._limits(timeout * (os.cpu_count() or 1) + 60, user))
    out, err = _Reader(proc.stdout), _Reader(proc.stderr)
    try:
        proc.wait(timeout=timeout)
        timed_out = False
    except subprocess.TimeoutExpired:
        timed_out = True
    finally:
        try:
            os.killpg(proc.pid, 9)
        except (ProcessLookupError, PermissionError):
            pass
        if user is not None:
            workers._kill_user(user.pw_uid)
        proc.wait()
        policy.unlink(missing_ok=True)
        shutil.rmtree(home, ignore_errors=True)
        if user is not None:  # the kit copies (the reference, in the kit's own runs) are the grader's again
            for root in roots:
                workers.own_tree(root, pwd_root())
            for parent, mode in reversed(opened):
                os.chmod(parent, mode)
    stdout, stderr = out.text(), err.text()
    if timed_out:
        pytest.fail(f"`python {' '.join(map(str, args))}` did not finish in {timeout} s; "
                    f"last output:\n{stdout[-3000:]}", pytrace=False)
    return subprocess.CompletedProcess(args, proc.returncode, stdout, stderr)


def pwd_root():
    import pwd
    return pwd.getpwuid(0)


class _Reader:
    """Reads a pipe to its end in a thread, keeping the first SCRIPT_OUTPUT_LIMIT characters."""

    def __init__(self, pipe):
        import threading
        self.data, self.dropped = bytearray(), 0
        self.thread = threading.Thread(target=self._run, args=(pipe,), daemon=True)
        self.thread.start()

    def _run(self, pipe):
        for chunk in iter(lambda: pipe.read(65536), b""):
            room = SCRIPT_OUTPUT_LIMIT - len(self.data)
            self.data += chunk[:max(room, 0)]
            self.dropped += max(0, len(chunk) - max(room, 0))

    def text(self) -> str:
        self.thread.join(timeout=5)
        more = f"\n[... {self.dropped} more bytes of output left out ...]" if self.dropped else ""
        return self.data.decode("utf-8", "replace") + more


# ---- feedback: kit.explain and the Keras 3 hints ---------------------------------------------

def keras3_hint(exc: BaseException):
    """The one-line Keras 3 way for a known Keras-2-habit error in exc (or its causes), or None."""
    hint = getattr(exc, "hint", None)  # an error from a worker carries its own
    return hint or sandbox.hint_for(sandbox.error_chain(exc))


KERAS3_HINTS = sandbox.KERAS3_HINTS


def _student_file(filename: str):
    """(name shown, origin) for a frame in the submission's graded code, else None."""
    if filename in _SPLICED:
        return _SPLICED[filename]
    try:
        rel = Path(filename).resolve().relative_to(KIT_ROOT)
    except (ValueError, OSError):
        return None
    parts = rel.parts
    if len(parts) == 2 and parts[0].startswith("Problem_") and parts[1].endswith(".py") \
            and parts[1][:-3] in GRADED.get(int(parts[0][8:]) if parts[0][8:].isdigit() else 0, ()):
        return rel.as_posix(), None
    return None


def _shown_path(path) -> str:
    """A graded file's name as the student knows it (Problem_1/svm_tf.py), else the path."""
    info = _student_file(str(path))
    return info[0] if info else str(path)


def _submission_line(path, lineno):
    """The submission's line number of a line of `path` (a spliced file maps back)."""
    info = _SPLICED.get(str(path))
    if info and lineno and 0 < lineno <= len(info[1]):
        return info[1][lineno - 1]
    return lineno


def student_frames(tb) -> list[str]:
    """The traceback frames of the submission's own graded files, as 'File, line, in f' lines.

    Frames in code that load_part took from the reference show no source."""
    files = {}
    for frame in traceback.extract_tb(tb):
        info = _student_file(frame.filename)
        if info is not None:
            files[frame.filename] = info
    return sandbox.format_frames(tb, files)


def what_it_did(exc: BaseException) -> str:
    """A failure's own message: an assertion's message, pytest.fail's text, or the error raised."""
    if hasattr(exc, "type_name"):  # workers.SubmissionRaised: an error of the submission's code
        return exc.message.strip() if exc.import_error else f"raised {exc.type_name}: {exc.message}".strip()
    if isinstance(exc, AssertionError):
        text = str(exc)
        # pytest's assertion rewriting appends "assert <expression>": keep the human sentence.
        head, sep, _ = text.partition("\nassert ")
        return head.strip() if sep and head.strip() else (text.strip() or "a check failed")
    if isinstance(exc, pytest.fail.Exception):
        return str(exc.msg if getattr(exc, "msg", None) is not None else exc).strip()
    if type(exc).__name__ == "WorkerFailed":
        return str(exc).strip()
    return f"raised {type(exc).__name__}: {sandbox.clean_message(str(exc))}".strip()


def failure_text(exc: BaseException, sentence=None) -> str:
    """The short report of a failure: sentence, what the submission did, Keras 3 hint, where."""
    lines = [sentence] if sentence else []
    what = what_it_did(exc)
    lines.append(f"What the submission did: {what}" if sentence else what)
    hint = keras3_hint(exc)
    if hint:
        lines.append(hint)
    frames = exc.frames if hasattr(exc, "type_name") else student_frames(exc.__traceback__)
    if frames and not what.startswith("Could not import"):
        lines.append("Where, in your code (most recent call last):\n" + "".join(frames).rstrip())
    if FULL_TRACE:
        lines.append("Full traceback:\n" + "".join(traceback.format_exception(exc)).rstrip())
    return "\n".join(lines)


class ExplainedFailure(pytest.fail.Exception):
    """A graded test's failure, reported as explain() worded it."""

    def __init__(self, text: str, sentence: str):
        super().__init__(text, pytrace=False)
        self.sentence = sentence


@contextlib.contextmanager
def explain(sentence: str):
    """Wrap a graded test's body: a failure inside reports `sentence` first (what the part must
    do, in the handout's terms), then what the submission did, a Keras 3 hint where the error is
    a known Keras 2 habit, and the frames of the submission's own code."""
    try:
        yield
    except (ExplainedFailure, pytest.skip.Exception, pytest.xfail.Exception, KeyboardInterrupt):
        raise
    except (Exception, SystemExit, pytest.fail.Exception) as exc:  # sys.exit() in student code too
        # from None: the message already holds what happened and where (the student's frames);
        # pytest would print the chained error's internals again.
        raise ExplainedFailure(failure_text(exc, sentence), sentence) from None
