"""The grader's own tests use the grading suite's pytest plugin (grader/plugin.py)."""
pytest_plugins = ["grader.plugin"]
