"""What the tests use when they grade: the kit under test, its modules, its workers, the feedback.

The shipped tests say `import kit`: for students that is tests/kit.py (their own code, in their
own process); when grading, grader/plugin.py puts this module in its place, and in a worker the
probes' `kit` is grader/sandbox/worker/runtime.py. The names below are the same in all three.

    import kit
    svm_tf = kit.load(1, "svm_tf")              # the submission's svm_tf.py (tests without points)
    ref = kit.load(1, "svm_tf", source="ref")   # the reference (grading tests only)
    w = kit.part("1.ii")                        # the worker of part 1.ii: a pointed test's only
    value = w.call(probes_p1.call_output, ...)  #   way to the submission; a probe runs there

    @pytest.mark.part("1.ii", points=2)
    def test_call():
        with kit.explain("Problem 1 (ii): SVM.call(x, is_prediction=False) must return xW - b."):
            ...
"""
from __future__ import annotations

from pathlib import Path

import pytest

from grader import layout, run
from grader.feedback import ExplainedFailure, explain, failure_text, student_frames  # noqa: F401
from grader.layout import REPO_ROOT, datasets_dir  # noqa: F401
from grader.loading import load, load_part, make_problem_dir  # noqa: F401
from grader.sandbox.client import SubmissionRaised, WorkerFailed  # noqa: F401
from grader.sandbox.scripts import run_script, script_env  # noqa: F401


def worker(part: str):
    """The worker process of handout part `part` ("1.ii") for the kit root under test: the only
    place submission code runs in a pointed test."""
    from grader.sandbox import client
    return client.worker(layout.check_part(part))


part = worker
PartFailed = WorkerFailed


def module(name: str, whole: bool = False):
    """Inside a probe run in this process (the "inprocess" mode): see runtime.module."""
    from grader.sandbox.worker import runtime
    return runtime.module(name, whole)


def patch(obj, name: str, value) -> None:
    from grader.sandbox.worker import runtime
    runtime.patch(obj, name, value)


def workdir():
    from grader.sandbox.worker import runtime
    return runtime.workdir()


def __getattr__(name):
    if name == "PART":  # the running probe's part, as the runtime has it
        from grader.sandbox.worker import runtime
        return runtime.PART
    raise AttributeError(name)


def hidden_seed(name: str) -> int:
    """The seed of a test's hidden inputs: drawn on the trusted side per run, never sent to a
    worker (see run.hidden_seed)."""
    return run.hidden_seed(name)


def hidden_rng(name: str):
    """A numpy Generator seeded with hidden_seed(name)."""
    import numpy as np
    return np.random.default_rng(hidden_seed(name))


def read_output(folder, rel: str, limit: int = 64 << 20) -> bytes:
    """The bytes of a file a script or worker wrote at folder/rel, read as the grader may read
    a folder the student user could write: no link followed at any step (userfiles.open_folder,
    then the file opened relative to its folder), a regular file only, at most `limit` bytes.
    Raises AssertionError saying what is wrong (missing, a link, too large)."""
    import os
    import stat

    from grader.sandbox import userfiles
    path = Path(folder, rel)
    try:
        dir_fd = userfiles.open_folder(path.parent)
        try:
            fd = os.open(path.name, userfiles.FILE_FLAGS, dir_fd=dir_fd)
        finally:
            os.close(dir_fd)
    except FileNotFoundError:
        raise AssertionError(f"no {rel} was written") from None
    except OSError as exc:  # ELOOP / ENOTDIR: a link, or not a folder, where one must be
        raise AssertionError(f"{rel} is not a plain file in a plain folder ({exc.strerror})") from None
    with os.fdopen(fd, "rb") as f:
        info = os.fstat(f.fileno())
        assert stat.S_ISREG(info.st_mode), f"{rel} is not a regular file"
        assert info.st_size <= limit, f"{rel} holds {info.st_size} bytes (at most {limit} expected)"
        return f.read(limit + 1)[:limit]


def kit_root():
    return run.KIT_ROOT


def shared_dataset(*parts: str):
    """Path of a real data set: ../shared/datasets (or $KIT_DATASETS), else where the handout
    puts it in the kit (Problem_1/pedestrian_dataset.npz, Problem_2/datasets/); or skip saying so."""
    path = datasets_dir().joinpath(*parts)
    if path.exists():
        return path
    place = layout.KIT_DATA_PLACES.get(parts[0]) if parts else None
    in_kit = REPO_ROOT.joinpath(place, *parts[1:]) if place else None
    if in_kit is not None and in_kit.exists():
        return in_kit
    if in_kit is not None and not datasets_dir().exists():  # the student kit: no ../shared
        pytest.skip(f"this test needs the course data set: put it at "
                    f"{in_kit.relative_to(REPO_ROOT).as_posix()}"
                    f"{'/' if not parts[1:] else ''} (see the handout's data link)")
    pytest.skip(f"real data not found at {path}: this test needs the course data set "
                "(../shared/datasets beside the repository, or set KIT_DATASETS)")
