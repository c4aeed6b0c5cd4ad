"""Time limits count CPU time, at most the wall time, with a wall cap (grader/sandbox/limits.py):
a loaded machine does not stop correct code, and every hang still ends."""
import subprocess
import sys
import time

import pytest

from grader.sandbox import limits

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


def run_until_expired(code: str, allowance: float) -> float:
    proc = subprocess.Popen([sys.executable, "-c", code])
    try:
        clock = limits.Clock(proc.pid, allowance)
        while not clock.expired():
            time.sleep(0.05)
            assert clock.wall() < 20, "the clock never expired"
        return clock.wall()
    finally:
        proc.kill()
        proc.wait()


def test_busy_code_is_stopped_once_its_cpu_time_is_used_up():
    wall = run_until_expired("while True: pass", 1.0)
    assert 1.0 <= wall < limits.WALL_FACTOR * 1.0


def test_code_that_sleeps_is_stopped_at_the_wall_cap():
    wall = run_until_expired("import time; time.sleep(60)", 1.0)
    assert limits.WALL_FACTOR * 1.0 <= wall < limits.WALL_FACTOR * 1.0 + 2


def test_code_sharing_the_cpu_is_charged_what_it_got():
    """A busy child that gets a fraction of a core (three of them on one core) is charged about
    its share, so it runs for longer than its allowance on the clock before it is stopped."""
    import os
    if not hasattr(os, "sched_setaffinity"):
        pytest.skip("no CPU affinity here")
    code = "import os; os.sched_setaffinity(0, {0})\nwhile True: pass"
    others = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(2)]
    try:
        wall = run_until_expired(code, 1.0)
    finally:
        for p in others:
            p.kill()
            p.wait()
    assert wall > 1.5, f"a third of a core for {wall:.1f} s charged as if it had the core"
