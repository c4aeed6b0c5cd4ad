"""Import a problem's modules from the kit root under test, in the trusted process.

Graded files (the ones students edit) come from the kit root (--kit-root, default: this
repository); given files (HOG.py, utils.py, ...) always from this repository, so a submission
cannot break grading by editing them. Each problem's modules are loaded under their own names,
so Problem_1/utils.py and Problem_2/utils.py never collide.

The submission's code is imported here only by tests without points (the shipped self-checks
of the given code, the grader's own tests); a pointed test runs it in a worker (sandbox/client).
"""
from __future__ import annotations

import atexit
import shutil
import tempfile
import traceback
from pathlib import Path

import kitcore
import pytest

from grader import feedback, layout, regions, run, source, tripwire
from grader.sandbox.worker import messages

_cache: dict[tuple, object] = {}
_splice_dir: Path | None = None
PROBLEM_DIRS: list[Path] = []  # folders make_problem_dir made: scripts may write in them


def clear() -> None:
    """Forget every imported module (the gate grades several kit roots in one process)."""
    _cache.clear()
    run.DEPENDS.clear()


def _root_for(problem: int, name: str, origin: str) -> Path:
    if origin == "ref":
        return layout.REPO_ROOT
    if origin == "kit":
        return run.KIT_ROOT
    if origin != "auto":
        raise ValueError(f"source must be 'auto', 'kit' or 'ref', not {origin!r}")
    return run.KIT_ROOT if layout.is_graded(problem, name) else layout.REPO_ROOT


class LazyModule(kitcore.LazyModule):
    """Stands for a kit module and imports it on first use, inside the test that uses it.

    Test files say `svm_tf = load(1, "svm_tf")` at module level; a submission that does not
    import (or hangs importing) then fails the tests that use it, not the collection of the
    whole run. Attribute reads and writes (monkeypatch.setattr) go to the real module.
    """

    __slots__ = ("_spec",)

    def __init__(self, problem, name, origin, part=None):
        object.__setattr__(self, "_spec", (problem, name, origin, part))

    @property
    def __dict__(self):
        # monkeypatch reads target.__dict__ to restore attributes: give it the module's.
        module = _cache.get(_cache_key(*object.__getattribute__(self, "_spec")))
        return module.__dict__ if module is not None and not isinstance(module, str) else {}

    def _module(self):
        problem, name, origin, part = object.__getattribute__(self, "_spec")
        if run.POINTED_TEST and layout.is_graded(problem, name) and origin != "ref":
            pytest.fail(f"harness error in {run.POINTED_TEST}: a pointed test must run the submission's "
                        f"{layout.rel_path(problem, name)} in a worker (kit.worker), never in the test "
                        "process", pytrace=False)
        if origin != "ref":
            run.log_access(problem, name, part)
        return _load_now(problem, name, origin, part)

    def __repr__(self):
        problem, name, origin, part = object.__getattribute__(self, "_spec")
        return f"<kit module {layout.rel_path(problem, name)} ({f'part {part}' if part else origin})>"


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
    reference's regions of every other part; code outside the regions is the submission's."""
    layout.check_part(part, problem)
    if not layout.is_graded(problem, name):
        return load(problem, name)
    return LazyModule(problem, name, "kit", part)


def _cache_key(problem: int, name: str, origin: str, part=None) -> tuple:
    key = (problem, name, str(_root_for(problem, name, origin)))
    return key + (part,) if part and layout.is_graded(problem, name) else key


def _load_now(problem: int, name: str, origin: str, part=None):
    key = _cache_key(problem, name, origin, part)
    if key not in _cache:
        if len(key) == 4:
            _cache[key] = _import_part(problem, name, part)
        else:
            root = Path(key[2])
            tag = "ref" if root == layout.REPO_ROOT else "kit"
            _cache[key] = _import(problem, name, root / layout.rel_path(problem, name),
                                  f"p{problem}_{name.replace('-', '_')}_{tag}", origin)
    result = _cache[key]
    if isinstance(result, str):
        pytest.fail(result, pytrace=False)
    return result


def part_source(problem: int, name: str, part: str, sub_text: str):
    """(text, origin) of a graded file for the tests of `part`: the submission's regions of the
    part and the reference's other regions (origin as regions.splice gives it; None: the
    submission's own lines). A region that cannot be found keeps the submission's code, and the
    run's notes say which and why."""
    return _with_reference(problem, name, sub_text, lambda sub, ref, rel: regions.splice(sub, ref, part, rel))


def given_code_source(problem: int, name: str, part: str, sub_text: str):
    """(text, origin) of a graded file for an end-to-end check of `part` in the given program:
    the repository's file with the submission's regions of `part` (regions.transplant); the
    submission's whole file where that cannot be built, and the run's notes say why."""
    return _with_reference(problem, name, sub_text, lambda sub, ref, rel: regions.transplant(sub, ref, part, rel))


def _with_reference(problem: int, name: str, sub_text: str, build):
    """build(sub_text, reference text, rel) -> (text or None, origin, notes), where the
    repository has the file and the submission differs from it; the notes go to the run."""
    rel = layout.rel_path(problem, name)
    ref_path = layout.REPO_ROOT / rel
    if run.grading_reference() or not ref_path.is_file():
        return sub_text, None
    ref_text = source.read(ref_path)
    if sub_text == ref_text:
        return sub_text, None
    text, origin, notes = build(sub_text, ref_text, rel)
    for n in notes:
        run.note(n, n)
    return (text, origin) if text is not None else (sub_text, None)


def _import_part(problem: int, name: str, part: str):
    rel = layout.rel_path(problem, name)
    sub_path = run.KIT_ROOT / rel
    if not sub_path.is_file():
        return f"{rel} is missing from the kit under test ({run.KIT_ROOT}): hand in your {rel}"
    sub_text = source.read(sub_path)
    text, origin = part_source(problem, name, part, sub_text)
    if origin is None:
        return _load_now(problem, name, "kit")
    path = _splice_root() / f"{len(run.SPLICED)}-{part}" / rel  # one folder per spliced file
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    run.SPLICED[str(path)] = (rel, origin)
    modname = f"p{problem}_{name.replace('-', '_')}_part{part.replace('.', '_')}"
    return _import(problem, name, path, modname, "kit", part, file_as=sub_path)


def _splice_root() -> Path:
    global _splice_dir
    if _splice_dir is None:
        _splice_dir = Path(tempfile.mkdtemp(prefix="kit-parts-"))
        atexit.register(shutil.rmtree, _splice_dir, True)
        if tripwire.armed():
            tripwire.forbid(_splice_dir)
    return _splice_dir


def _import(problem: int, name: str, path: Path, modname: str, origin: str, part=None, file_as=None):
    rel = layout.rel_path(problem, name)
    if not path.is_file():
        return f"{rel} is missing from the kit under test ({path.parents[1]}): hand in your {rel}"
    text = source.read(path)
    # Sibling imports (`from utils import ...`) must see this problem's modules: given ones
    # from the repository, graded ones from the same root as the importer (spliced for the same
    # part where the importer is).
    # The student's own modules beside the graded file come from the kit root, whole.
    siblings = {}
    # A given file's siblings are the repository's only (its `import numpy` is numpy's).
    own_code = origin != "ref" and name not in layout.GIVEN[problem]
    helpers = layout.helper_files(run.KIT_ROOT, problem) if own_code else {}
    for sib in source.imports(text, set(layout.GRADED[problem]) | set(layout.GIVEN[problem]) | set(helpers)):
        if sib == name:
            continue
        if sib in helpers:
            siblings[sib] = _load_helper(problem, sib, helpers[sib])
            continue
        if layout.is_graded(problem, sib):
            run.DEPENDS.setdefault((problem, name, part), set()).add((problem, sib, part))
        siblings[sib] = _load_now(problem, sib, origin if layout.is_graded(problem, sib) else "auto", part)
    try:
        return kitcore.exec_file(modname, path, siblings, file_as=file_as)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # a broken or hanging submission fails only its own tests
        shown = feedback.shown_path(path)
        if isinstance(exc, SyntaxError):
            where = f"  {shown}, line {feedback.submission_line(path, exc.lineno)}\n    {(exc.text or '').strip()}\n"
        else:
            where = "".join(feedback.student_frames(exc.__traceback__)) or "".join(
                traceback.format_exception(exc, limit=-3))
        what = messages.missing_module(exc, problem) or f"{type(exc).__name__}: {exc.args[0] if exc.args else exc}"
        return f"Could not import {shown}: {what}\n{where}"


def _load_helper(problem: int, name: str, path: Path):
    key = (problem, name, str(path), "helper")
    if key not in _cache:
        _cache[key] = _import(problem, name, path, f"p{problem}_{name}_own", "kit")
    result = _cache[key]
    if isinstance(result, str):
        raise ImportError(result)
    return result


def make_problem_dir(tmp_path: Path, problem: int) -> Path:
    """A runnable copy of Problem_<problem> in tmp_path: given files from the repository,
    graded files and the student's own modules from the kit root. Scripts write ../plots etc.
    inside tmp_path."""
    dst = Path(tmp_path) / f"Problem_{problem}"
    dst.mkdir(parents=True, exist_ok=True)
    for f in (layout.REPO_ROOT / f"Problem_{problem}").iterdir():
        if f.is_file() and f.suffix in {".py", ".ipynb"}:
            shutil.copy2(f, dst / f.name)
    for name in layout.GRADED[problem]:
        run.log_access(problem, name)
        path = run.KIT_ROOT / layout.rel_path(problem, name)
        if not path.is_file():
            pytest.fail(f"{layout.rel_path(problem, name)} is missing from the kit under test ({run.KIT_ROOT}): "
                        f"hand in your {layout.rel_path(problem, name)}", pytrace=False)
        (dst / f"{name}.py").write_text(source.read(path), encoding="utf-8")
    for name, path in layout.helper_files(run.KIT_ROOT, problem).items():
        (dst / f"{name}.py").write_text(source.read(path), encoding="utf-8")
    PROBLEM_DIRS.append(Path(tmp_path).resolve())
    if tripwire.armed():  # the scripts' copy of the student's files: data to this process
        tripwire.forbid(dst)
    return dst
