"""Check that `pip install -r requirements.txt` can install on every platform students use.

    python dev/check_platforms.py                 # all platforms x Python 3.10-3.13
    python dev/check_platforms.py --python 3.11   # one Python version

For each (platform, Python) pair it asks pip's resolver, without installing anything,
whether binary wheels exist for requirements.txt and everything it pulls in
(`pip install --dry-run --only-binary=:all: --platform ... --python-version ...`).
pip evaluates environment markers against the machine it runs on, not the target
platform, so the markers of requirements.txt (tensorflow-cpu on x86_64 Linux/Windows,
tensorflow elsewhere) are evaluated here for the target and the selected lines handed to
pip. Exit status 1 when some pair cannot install. Needs access to the package index.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from packaging.requirements import Requirement

REPO_ROOT = Path(__file__).resolve().parents[1]
PYTHONS = ["3.10", "3.11", "3.12", "3.13"]


@dataclass(frozen=True)
class Platform:
    name: str
    tags: tuple[str, ...]          # pip --platform values (older manylinux tags listed too)
    markers: dict                   # environment-marker values on that platform


def _linux(machine: str) -> Platform:
    tags = tuple(f"manylinux_2_{v}_{machine}" for v in (28, 27, 17)) + (f"manylinux2014_{machine}",)
    return Platform(f"Linux {machine}", tags, {"sys_platform": "linux", "platform_system": "Linux",
                                               "os_name": "posix", "platform_machine": machine})


PLATFORMS = [
    _linux("x86_64"),
    _linux("aarch64"),
    Platform("macOS arm64 (Apple silicon)", ("macosx_14_0_arm64",),
             {"sys_platform": "darwin", "platform_system": "Darwin", "os_name": "posix",
              "platform_machine": "arm64"}),
    Platform("Windows x86_64", ("win_amd64",),
             {"sys_platform": "win32", "platform_system": "Windows", "os_name": "nt",
              "platform_machine": "AMD64"}),
]


def requirements_for(platform: Platform, python: str, path: Path = REPO_ROOT / "requirements.txt") -> list[str]:
    """The lines of requirements.txt whose markers hold on (platform, python), markers removed."""
    env = dict(platform.markers, python_version=python, python_full_version=f"{python}.0",
               implementation_name="cpython", platform_python_implementation="CPython")
    selected = []
    for line in path.read_text().splitlines():
        line = line.split(" #")[0].strip()
        if not line or line.startswith("#"):
            continue
        req = Requirement(line)
        if req.marker is None or req.marker.evaluate(env):
            req.marker = None
            selected.append(str(req))
    return selected


def check(platform: Platform, python: str, reqs: list[str] | None = None) -> tuple[bool, str]:
    """(installable, pip's last lines) for one platform and Python version (default: requirements.txt)."""
    reqs = requirements_for(platform, python) if reqs is None else reqs
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "pip", "install", "--dry-run", "--quiet", "--ignore-installed",
               "--only-binary=:all:", "--python-version", python, "--target", tmp,
               "--disable-pip-version-check"]
        for tag in platform.tags:
            cmd += ["--platform", tag]
        proc = subprocess.run(cmd + reqs, capture_output=True, text=True, timeout=900)
    lines = [l for l in (proc.stdout + proc.stderr).splitlines() if "is ignored" not in l]
    return proc.returncode == 0, "\n".join(lines[-6:])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--python", action="append", choices=PYTHONS, help="default: all of " + ", ".join(PYTHONS))
    parser.add_argument("--jobs", type=int, default=8, help="resolutions run at once (network-bound)")
    parser.add_argument("--ci", action="store_true",
                        help=f"CI's subset: every platform with the oldest and newest Python ({PYTHONS[0]}, {PYTHONS[-1]}), "
                             "where wheels go missing first")
    args = parser.parse_args(argv)
    pythons = args.python or ([PYTHONS[0], PYTHONS[-1]] if args.ci else PYTHONS)
    pairs = [(p, v) for p in PLATFORMS for v in pythons]
    with ThreadPoolExecutor(args.jobs) as pool:
        results = list(pool.map(lambda pv: check(*pv), pairs))
    failed = 0
    for (platform, python), (ok, tail) in zip(pairs, results):
        print(f"{'ok  ' if ok else 'FAIL'} {platform.name:<30} Python {python}")
        if not ok:
            failed += 1
            print("     " + tail.replace("\n", "\n     "))
    print(f"{len(pairs) - failed} of {len(pairs)} platform/Python pairs can install requirements.txt")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
