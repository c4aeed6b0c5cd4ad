"""Adding a graded part takes three files: the region in the reference, the test (with a probe
of the problem's probe module), and its points. The parts, their order, the starter kit, the
starter README's tables and the score table all come from the regions; points.toml is checked
against them. This test adds a made-up part 1.xx to a copy of the kit and follows it through."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from grader import layout, points

REPO = Path(__file__).resolve().parents[2]
PART = "1.xx"

REGION = '''

def triple(x):
    """Three times x (a made-up part of this kit's own test)."""
    ######### Your code starts here #########
    # Problem 1 (xx): return 3 * x.
    return 3 * x
    ######### Your code ends here #########
'''

TEST = '''import numpy as np
import pytest

import kit
from problem_1 import probes_p1


@pytest.mark.part("1.xx")
def test_triple_triples():
    with kit.explain("Problem 1 (xx): triple(x) must return 3 * x."):
        x = kit.hidden_rng("triple").normal(size=5)
        (got,) = kit.part("1.xx").call(probes_p1.basis_features, "triple", x)
        assert np.allclose(got, 3 * x), f"triple gave {got}, expected {3 * x}"
'''


def test_points_name_every_region_part():
    """tests/points.toml gives points to exactly the parts of the reference's regions."""
    points.check_parts()


def copy_kit(dst: Path) -> Path:
    skip = shutil.ignore_patterns(".git", ".venv", "build", "__pycache__", "plots", "*.pyc",
                                  "retrain_logs", "trained_models", "hog_model", "datasets")
    shutil.copytree(REPO, dst, ignore=skip)
    return dst


@pytest.fixture(scope="module")
def kit_with_a_part(tmp_path_factory):
    root = copy_kit(tmp_path_factory.mktemp("added") / "kit")
    with open(root / "Problem_1" / "svm_tf.py", "a", encoding="utf-8") as f:       # 1. the region
        f.write(REGION)
    (root / "tests" / "problem_1" / "test_added_part_grading.py").write_text(TEST)  # 2. the test
    toml = root / "tests" / "points.toml"                                           # 3. its points
    toml.write_text(toml.read_text().replace('"1.viii" = 4', '"1.viii" = 4\n"1.xx" = 3'))
    return root


def test_the_part_is_a_part(kit_with_a_part):
    parts = layout.code_parts(kit_with_a_part)
    assert PART in parts and parts.index(PART) == parts.index("1.viii") + 1, parts   # handout order
    table = points.load(kit_with_a_part / "tests" / "points.toml")
    points.check_parts(table, parts)


def test_removing_its_points_fails(kit_with_a_part):
    table = points.load(kit_with_a_part / "tests" / "points.toml")
    del table["parts"][PART]
    with pytest.raises(points.PointsFileError, match=r"missing: 1\.xx"):
        points.check_parts(table, layout.code_parts(kit_with_a_part))
    table = points.load(REPO / "tests" / "points.toml")   # and points for a region that is gone
    with pytest.raises(points.PointsFileError, match=r"points for no graded region: 1\.xx"):
        points.check_parts(dict(table, parts={**table["parts"], PART: 3}), layout.CODE_PARTS)


def test_the_starter_has_its_stub_and_its_rows(kit_with_a_part, tmp_path):
    out = tmp_path / "starter"
    proc = subprocess.run([sys.executable, "-m", "grader", "make-starter", "--out-dir", str(out)],
                          cwd=kit_with_a_part, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    text = (out / "Problem_1" / "svm_tf.py").read_text()
    assert 'raise NotImplementedError("Problem 1 (xx)' in text and "\n    return 3 * x\n" not in text
    readme = (out / "README.md").read_text()
    assert "| 1.xx |" in readme, "the starter README's parts table must list the new part"
    assert not (out / "tests" / "problem_1" / "test_added_part_grading.py").exists()


@pytest.mark.slow
def test_it_is_graded_with_its_points(kit_with_a_part, tmp_path):
    if not (layout.datasets_dir() / "P1_pedestrians").exists():
        pytest.skip(f"the course data is not at {layout.datasets_dir()}")
    out = tmp_path / "r.json"
    env = dict(os.environ, KIT_DATASETS=str(layout.datasets_dir()))
    proc = subprocess.run([sys.executable, "-m", "grader", "grade", str(kit_with_a_part), "-o", str(out),
                           "-p", "1", "--only", "triple or test_call_shapes_and_labels"],
                          cwd=kit_with_a_part, capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out.read_text())
    assert data["parts"][PART]["score"] == data["parts"][PART]["max_score"] == 3, data["parts"]
    assert list(data["parts"]) == ["1.ii", PART], data["parts"]   # in handout order
