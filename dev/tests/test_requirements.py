"""`pip install -r requirements.txt` must work on every platform students use (instructor test).

Asks pip's resolver (dry run, binary wheels only) for Linux x86_64 / aarch64, macOS arm64
and Windows x86_64 on Python 3.10-3.13. Needs the package index; skips, saying so, offline.
"""
import os
import subprocess
import sys

import pytest


from dev import check_platforms
MAC = next(p for p in check_platforms.PLATFORMS if p.markers["sys_platform"] == "darwin")
LINUX_X86 = check_platforms.PLATFORMS[0]


@pytest.fixture(scope="module")
def index_reachable():
    proc = subprocess.run([sys.executable, "-m", "pip", "index", "versions", "packaging"],
                          capture_output=True, text=True, timeout=120)
    if proc.returncode != 0:
        pytest.skip("the package index cannot be reached: platform resolution not checked")


def test_markers_pick_the_build_that_has_wheels():
    for platform, expected in ((MAC, "tensorflow"), (LINUX_X86, "tensorflow-cpu")):
        names = [r.split("<")[0].split(">")[0] for r in check_platforms.requirements_for(platform, "3.11")]
        tf = [n for n in names if n.startswith("tensorflow") and n != "tensorboard"]
        assert tf == [expected], f"{platform.name}: requirements.txt selects {tf}, expected [{expected!r}]"


def test_the_check_catches_a_platform_without_wheels(index_reachable):
    # The defect this guards against: tensorflow-cpu has no macOS arm64 wheel.
    ok, tail = check_platforms.check(MAC, "3.11", ["tensorflow-cpu>=2.18,<2.22"])
    assert not ok, f"pip resolved tensorflow-cpu on macOS arm64, the check cannot fail:\n{tail}"


@pytest.mark.timeout(1200)
def test_requirements_install_on_every_platform_and_python(index_reachable):
    """CI: each platform with the oldest and newest Python; REQUIREMENTS_ALL=1 (or
    `python dev/check_platforms.py`) every pair."""
    subset = [] if os.environ.get("REQUIREMENTS_ALL") else ["--ci"]
    proc = subprocess.run([sys.executable, str(check_platforms.__file__), *subset], capture_output=True,
                          text=True, timeout=1100)
    assert proc.returncode == 0, "requirements.txt cannot install everywhere:\n" + proc.stdout[-4000:]
