"""What a student reads when a graded test fails.

    with kit.explain("Problem 1 (ii): SVM.call(x, is_prediction=False) must return xW - b."):
        ...

A failure inside reports that sentence first (what the part must do, in the handout's terms),
then "What the submission did: ..." (the check's own message, with numbers), a one-line Keras 3
hint where the error is a known Keras 2 habit, and the traceback frames of the submission's own
files (with its own line numbers). Never the test's source, pytest's assertion dumps or the
grader's paths.
"""
from __future__ import annotations

import contextlib
import re
import traceback
from pathlib import Path

import pytest

from grader import layout, run
from grader.sandbox.worker import messages


def keras3_hint(exc: BaseException):
    """The one-line Keras 3 way for a known Keras-2-habit error in exc (or its causes), or None."""
    hint = getattr(exc, "hint", None)  # an error from a worker carries its own
    return hint or messages.hint_for(messages.error_chain(exc))


def _student_file(filename: str):
    """(name shown, origin) for a frame in the submission's graded code or its own modules, else None."""
    if filename in run.SPLICED:
        return run.SPLICED[filename]
    try:
        rel = Path(filename).resolve().relative_to(run.KIT_ROOT)
    except (ValueError, OSError):
        return None
    parts = rel.parts
    if len(parts) == 2 and re.fullmatch(r"Problem_\d", parts[0]) and parts[1].endswith(".py") \
            and (layout.is_graded(int(parts[0][8:]), parts[1][:-3]) or layout.is_helper(int(parts[0][8:]), parts[1][:-3])):
        return rel.as_posix(), None
    return None


def shown_path(path) -> str:
    """A graded file's name as the student knows it (Problem_1/svm_tf.py), else the path."""
    info = _student_file(str(path))
    return info[0] if info else str(path)


def submission_line(path, lineno):
    """The submission's line number of a line of `path` (a spliced file maps back)."""
    info = run.SPLICED.get(str(path))
    if info and lineno and 0 < lineno <= len(info[1]):
        return info[1][lineno - 1]
    return lineno


def student_frames(tb) -> list[str]:
    """The traceback frames of the submission's own graded files, as 'File, line, in f' lines;
    frames in code taken from the reference show no source."""
    files = {}
    for frame in traceback.extract_tb(tb):
        info = _student_file(frame.filename)
        if info is not None:
            files[frame.filename] = info
    return messages.format_frames(tb, files)


# pytest's assertion rewriting appends "assert <expression>" and "where ..." lines to a
# message: internals (np.False_, <function all at 0x...>) that a student cannot act on.
_REWRITE_TAIL = re.compile(r"\n(assert |where |\+  where |\s+\+ |  where ).*", re.S)


def what_it_did(exc: BaseException) -> str:
    """A failure's own message: an assertion's message, pytest.fail's text, or the error raised."""
    if hasattr(exc, "type_name"):  # an error the submission's code raised in its worker
        return exc.message.strip() if exc.import_error else f"raised {exc.type_name}: {exc.message}".strip()
    if isinstance(exc, AssertionError):
        text = str(exc)
        head = _REWRITE_TAIL.sub("", "\n" + text if text.startswith("assert ") else text).strip()
        return head or "a check failed"
    if isinstance(exc, pytest.fail.Exception):
        return str(exc.msg if getattr(exc, "msg", None) is not None else exc).strip()
    if type(exc).__name__ == "WorkerFailed":
        return str(exc).strip()
    return f"raised {type(exc).__name__}: {messages.clean_message(str(exc))}".strip()


def without_rewrite_dumps(text: str) -> str:
    """text without the "assert <expression>" lines pytest appends to an assertion's message,
    and the "+  where ..." lines under them, wherever they stand (a message that quotes other
    failures, one per model layout, holds several)."""
    out, in_dump = [], False
    for line in text.split("\n"):
        if line.startswith("assert ") or (in_dump and re.match(r"\s*\+ |\s*where ", line)):
            in_dump = True
            continue
        in_dump = False
        out.append(line)
    return "\n".join(out)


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
    text = messages.short_lines("\n".join(lines))  # a dump of values is summarised
    if run.FULL_TRACE:
        text += "\nFull traceback:\n" + "".join(traceback.format_exception(exc)).rstrip()
    return text


GRADER_FAULT = "the grader itself failed in this check"


def _trusted_file(filename: str) -> bool:
    """A file of the test's or the grader's own code (tests/, grader/, dev/ of this kit)."""
    try:
        rel = Path(filename).resolve().relative_to(layout.REPO_ROOT)
    except (ValueError, OSError):
        return False
    return rel.parts[:1] in (("tests",), ("grader",), ("dev",))


def grader_fault(exc: BaseException) -> bool:
    """Whether exc is the grader's own error, not the submission's: raised in this (trusted)
    process by the test's or the grader's code, every frame of its traceback theirs, and neither
    an error of the code under test (from the worker: SubmissionRaised, WorkerFailed; in its
    chain too) nor a check of the test failing (an assertion, pytest.fail, a skip)."""
    if isinstance(exc, (AssertionError, pytest.fail.Exception, pytest.skip.Exception, SystemExit,
                        KeyboardInterrupt)):
        return False
    seen, e = set(), exc
    while e is not None and id(e) not in seen:   # its causes and contexts
        if hasattr(e, "type_name") or type(e).__name__ == "WorkerFailed":
            return False
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    frames = traceback.extract_tb(exc.__traceback__)
    return bool(frames) and all(_trusted_file(f.filename) for f in frames)


class ExplainedFailure(pytest.fail.Exception):
    """A graded test's failure, reported as explain() worded it. grader_error: the test's or the
    grader's own code failed (grader_fault), not the submission; the test still fails."""

    def __init__(self, text: str, sentence: str, grader_error: bool = False):
        super().__init__(text, pytrace=False)
        self.sentence = sentence
        self.grader_error = grader_error


@contextlib.contextmanager
def explain(sentence: str):
    """Wrap a graded test's body: a failure inside reports `sentence` first, then what the
    submission did, a Keras 3 hint where it applies, and the frames of the submission's code."""
    try:
        yield
    except (ExplainedFailure, pytest.skip.Exception, pytest.xfail.Exception, KeyboardInterrupt):
        raise
    except (Exception, SystemExit, pytest.fail.Exception) as exc:  # sys.exit() in student code too
        # from None: the message already holds what happened and where (the student's frames);
        # pytest would print the chained error's internals again.
        if grader_fault(exc):   # never blamed on the student
            what = f"raised {type(exc).__name__}: {messages.clean_message(str(exc))}".strip()
            text = (f"{sentence}\n{GRADER_FAULT[0].upper() + GRADER_FAULT[1:]}: {what}; not your code: "
                    "tell the course staff (the check counts as failed until they fix it).")
            if run.FULL_TRACE:
                text += "\nFull traceback:\n" + "".join(traceback.format_exception(exc)).rstrip()
            raise ExplainedFailure(text, f"{sentence} ({GRADER_FAULT}, not your code: tell the course "
                                   "staff)", grader_error=True) from None
        raise ExplainedFailure(failure_text(exc, sentence), sentence) from None


_FRAME = re.compile(r'^\s*File "([^"]+)", line (\d+), in (\S+)')
_PROBLEM_FILE = re.compile(r"(Problem_\d/[^/]+\.py)$")


def script_failure(command: str, proc, hide=()) -> str:
    """How a script run that failed reads to a student: the command and its exit status, its last
    lines of output, and of a traceback only the frames in the Problem files and the error itself
    (the sandbox's own frames and the grader's folders are not theirs to read). `hide`: folders
    whose paths are cut from the text (the grading's temporary copy of the kit)."""
    err = (proc.stderr or "").rstrip().splitlines()
    starts = [i for i, line in enumerate(err) if line.startswith("Traceback")]
    shown = err[:starts[-1]][-8:] if starts else err[-12:]
    if starts:
        body = err[starts[-1]:]
        frames = [f"  {m.group(1)}, line {f.group(2)}, in {f.group(3)}"
                  for f in map(_FRAME.match, body) if f
                  for m in [_PROBLEM_FILE.search(f.group(1))] if m]
        error = next((line for line in reversed(body) if line.strip() and not line.startswith(" ")), "")
        shown += (["Where, in the Problem files (most recent call last):", *frames] if frames else []) + [error]
    out = (proc.stdout or "").rstrip().splitlines()[-10:]
    text = "\n".join([f"`{command}` exited with status {proc.returncode}."]
                     + (["Its last output:", *out] if out else []) + shown)
    for folder in hide:
        text = text.replace(f"{folder}/", "").replace(str(folder), ".")
    text = text.replace(str(layout.datasets_dir().resolve()), "<data>")
    return messages.short_lines(text)


def message_faults(text: str, folders=()) -> list[str]:
    """What in a failure message breaks the rules of what a student is shown: a line over
    messages.MAX_LINE characters, a frame of the grader's or the tests' own code, a path of the
    grader's machine (the repository, temporary folders, `folders`). [] when it keeps them."""
    faults = []
    places = [str(layout.REPO_ROOT), "/tmp/", "/var/tmp/", "/run/kit-grader", *map(str, folders)]
    for line in (text or "").split("\n"):
        if len(line) > messages.MAX_LINE:
            faults.append(f"a line of {len(line)} characters")
        frame = _FRAME.match(line)
        if frame and re.search(r"(^|[/<])(grader|tests|dev)/|<kit>/", frame.group(1)):
            faults.append(f"a frame of the grader: {line.strip()[:120]}")
        hit = next((p for p in places if p in line), None)
        if hit:
            faults.append(f"a path of the grader's machine ({hit}): {line.strip()[:120]}")
    return faults
