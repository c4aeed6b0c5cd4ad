"""The grading suite's pytest plugin: --kit-root, the part / e2e markers, the score table and
the results files (grader/plugin.py)."""
pytest_plugins = ["grader.plugin"]
