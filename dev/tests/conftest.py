"""The grader's own tests use the grading suite's pytest plugin (grader/plugin.py)."""
import sys

import pytest

pytest_plugins = ["grader.plugin"]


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
