"""How an error reads to a student, on both sides of the worker wall: the frames of their own
files (with their own line numbers), a one-line Keras 3 hint for a known Keras 2 habit, and
error messages without terminal colours or Keras's "Exception encountered when calling" wrapper
(the last two from tests/kitcore.py, which the self-check shares; a worker gets a copy).
"""
from __future__ import annotations

import traceback


from kitcore import MAX_LINE, clean_message, error_chain, hint_for, short_lines  # noqa: F401  (the one table of hints)


def format_frames(tb, files: dict) -> list[str]:
    """'  Problem_1/svm_tf.py, line 12, in loss' lines for the frames in the submission's files.

    files: path -> (name shown, origin) where origin[i] is the submission's line number of line
    i + 1, or the label of the reference region that line came from (None: the lines are the
    submission's own). Frames in code taken from the reference show no source."""
    out = []
    for frame in traceback.extract_tb(tb):
        info = files.get(frame.filename)
        if info is None:
            continue
        shown, origin = info
        line, lineno = frame.line, frame.lineno
        if origin is not None and lineno is not None and 0 < lineno <= len(origin):
            lineno = origin[lineno - 1]
            if isinstance(lineno, str):
                out.append(f"  {shown}, in {frame.name} (the reference's code for {lineno})\n")
                continue
        out.append(f"  {shown}, line {lineno}, in {frame.name}\n" + (f"    {line}\n" if line else ""))
    return out


def missing_module(exc: BaseException, problem) -> str | None:
    """For `import critic_net` of a module neither handed in nor installed: a message naming the
    file the submission lacks (a bare "No module named 'critic_net'" does not say where it
    should have been); None for other errors."""
    name = getattr(exc, "name", None)
    if not isinstance(exc, ModuleNotFoundError) or not name or "." in name:
        return None
    return (f"{name}.py is imported but not in the submission's Problem_{problem}/ folder (nor is "
            f"{name} a package installed for grading): hand it in beside the graded file")
