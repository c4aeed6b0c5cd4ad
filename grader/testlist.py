"""The list of graded tests (collected from the repository's tests, not run), cached by a digest of
the tests: the maximum score comes from it, never from what happened to run."""
from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from grader import points
from grader.layout import GRADED, REPO_ROOT, SELECT
from grader.results import problem_of as _problem_of, write_json
from grader.runner import child_env, read_events
from grader.setup_checks import SetupError


def _tests_digest(problems=GRADED) -> str:
    h = hashlib.sha256()
    files = sorted((REPO_ROOT / "tests").glob("*.py")) + sorted((REPO_ROOT / "tests").glob("*.toml"))
    for p in problems:
        files += sorted((REPO_ROOT / "tests" / f"problem_{p}").rglob("*.py"))
    files += sorted((REPO_ROOT / "grader").glob("*.py"))  # the plugin and the points it gives
    for f in files:
        h.update(str(f.relative_to(REPO_ROOT)).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def build_manifest(only: str | None = None, cache_dir: Path | None = None) -> dict:
    """Every graded test of Problems 1-3, from the repository's tests (collected, not run).

    The maximum score comes from this list, never from what happened to run, so it is the
    same on every machine and for every submission (a test that never ran counts as failed).
    `only` is a pytest -k expression (a subset, for the kit's own fast tests).
    """
    try:
        points.check_parts()
    except points.PointsFileError as exc:
        raise SetupError(f"grader setup: {exc}") from None
    digest = _tests_digest(GRADED) + ("" if only is None else
                                      "-k" + hashlib.sha256(only.encode()).hexdigest()[:8])
    cache = (cache_dir or REPO_ROOT / "build" / "grading") / f"manifest-{digest}.json"
    if cache.is_file():
        return json.loads(cache.read_text())
    with tempfile.TemporaryDirectory(prefix="grade-manifest-") as tmp:
        events = Path(tmp) / "events.jsonl"
        cmd = [sys.executable, "-m", "pytest", *[f"tests/problem_{p}" for p in GRADED],
               "--collect-only", "-q", "-m", SELECT, "-p", "grader.events", "--color=no",
               *(["-k", only] if only else [])]
        proc = subprocess.run(cmd, cwd=REPO_ROOT, env=child_env(Path(tmp), events),
                              capture_output=True, text=True, timeout=600)
        collected = [e for e in read_events(events)[0] if e["event"] == "collected"]
        if proc.returncode != 0 or not collected:
            raise SetupError("grader setup: the repository's tests do not collect "
                             f"(pytest exit {proc.returncode}):\n{proc.stdout[-3000:]}{proc.stderr[-2000:]}")
    tests = [t for t in collected[-1]["tests"] if t["part"] is not None]
    manifest = {"digest": digest, "only": only, "tests": tests}
    if only is None:
        for p in GRADED:
            if not any(_problem_of(t) == p for t in tests):
                raise SetupError(f"grader setup: no graded test collected for Problem {p}")
    try:
        cache.parent.mkdir(parents=True, exist_ok=True)
        write_json(cache, manifest)
    except OSError:
        pass                                   # a read-only checkout: collect again next time
    return manifest
