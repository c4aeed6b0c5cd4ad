"""Instructor check (not shipped): the committed notebook carries no outputs.

Students execute and save the notebook (the handout asks for it), so this check would fail on
every submission: it stays here, with the instructors.
"""
import json

from grader.kit import REPO_ROOT


def test_the_committed_notebook_has_no_outputs():
    nb = json.loads((REPO_ROOT / "Problem_1" / "hog_visualization.ipynb").read_text(encoding="utf-8"))
    dirty = [i for i, c in enumerate(nb["cells"]) if c["cell_type"] == "code"
             and (c.get("outputs") or c.get("execution_count") is not None)]
    assert not dirty, (f"Problem_1/hog_visualization.ipynb: code cells {dirty} carry outputs or "
                       "execution counts; clear them (Kernel > Restart & Clear Output) before committing")
