"""The self-checks (check.py, KIT_SELF_CHECK=1) run in-process with tests/selfcheck.py; every
other pytest run in this repository grades through the grader's plugin."""
import os

pytest_plugins = ["selfcheck"] if os.environ.get("KIT_SELF_CHECK") else ["grader.plugin"]
