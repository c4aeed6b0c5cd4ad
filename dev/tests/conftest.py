"""The grader's own tests use the grading suite's pytest plugin (grader/plugin.py)."""
import sys
from pathlib import Path

import pytest

pytest_plugins = ["grader.plugin"]


def pytest_configure(config):
    # This folder's probe module: workers get it beside the problems' own probes.
    from grader import run
    run.EXTRA_PROBES[:] = [Path(__file__).with_name("probes_isolation.py")]


@pytest.fixture(autouse=True)
def _student_user_free():
    """Many tests here start a grading of their own (grade, the gate, the hostile suite), which
    waits for the student user's lock (one grading per user). Where an earlier test's workers in
    this process took it (plain pytest as root: tests/ first, then these), stop them and let the
    lock go first, or that grading would wait for this very process."""
    client = sys.modules.get("grader.sandbox.client")
    if client is not None and client.accounts.has_user_lock(client.accounts.sandbox_user()):
        client.stop_all()
    yield


@pytest.fixture(scope="session")
def _starter_once(tmp_path_factory):
    from grader.commands import make_starter
    out = tmp_path_factory.mktemp("starter-once") / "kit"
    make_starter.write_starter(out)
    return out


@pytest.fixture(scope="module")
def starter(_starter_once, tmp_path_factory):
    """The student starter kit (make-starter), a fresh copy per test module: cut once a run."""
    import shutil
    out = tmp_path_factory.mktemp("starter") / "kit"
    shutil.copytree(_starter_once, out, symlinks=True)
    return out
