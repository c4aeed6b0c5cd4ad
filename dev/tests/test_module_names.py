"""The module-level names the original starter's graded files offered their regions (SPEC.md:
their own constants and functions, their imports, what `from utils import *` gave) are there
again, in the reference and in the starter kit that make-starter cuts from it: a region that
uses one works in both."""
import ast

import pytest

from grader.commands import make_starter
from grader.kit import REPO_ROOT

P2_UTILS = ["IMG_SIZE", "IMG_SHAPE", "LABELS", "decode_jpeg", "normalize_image", "resize_image",
            "normalize_resize_image", "maybe_makedirs", "image_generator"]

NAMES = {
    "Problem_1/svm_tf.py": [
        "np", "tf", "plt", "os",
        # `from utils import *`: Problem_1/utils.py's functions and its own imports
        "generate_data_lin", "generate_data_non_lin", "generate_data_basis", "maybe_makedirs",
        "make_circles", "make_moons",
        "hog_descriptor", "identity_phi", "circle_phi", "inner_circle_phi", "SVM", "loss", "svm",
        "get_hog_data",
    ],
    "Problem_2/retrain.py": ["np", "tf", "keras", "BATCH_SIZE", "lr", "get_bottleneck_dataset",
                             "retrain", *P2_UTILS],
    "Problem_2/classify.py": ["np", "tf", "classify", *P2_UTILS],
    "Problem_2/detect.py": ["np", "tf", "plt", "compute_brute_force_classification",
                            "compute_convolutional_KxK_classification", "compute_and_plot_saliency",
                            "plot_classification", *P2_UTILS],
    "Problem_3/A2C.py": ["np", "tf", "plt", "NUM_EPISODES", "MAX_EP_STEPS", "GAMMA",
                         "NUM_TEST_EPISODES", "BATCH_SIZE", "MAX_REPLAY_BUFFER_SIZE",
                         "FAILURE_REWARD", "FROZEN_ACTOR_PATH", "Actor", "Critic", "run_actor",
                         "train_actor_critic"],
}


def module_names(text: str) -> set[str]:
    """Names bound at module level, found statically (no TensorFlow, no import of the file)."""
    names = set()
    for node in ast.parse(text).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names |= {(a.asname or a.name).split(".")[0] for a in node.names}
        elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names |= {n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)}
    return names


def test_every_graded_file_is_listed():
    graded = {str(p.relative_to(REPO_ROOT)) for p in REPO_ROOT.glob("Problem_*/*.py")
              if make_starter.START in p.read_text()}
    assert graded == set(NAMES)


@pytest.mark.parametrize("rel", sorted(NAMES))
def test_original_names_are_module_level_in_reference_and_starter(rel, starter):
    for root, what in ((REPO_ROOT, "reference"), (starter, "starter kit")):
        missing = sorted(set(NAMES[rel]) - module_names((root / rel).read_text(encoding="utf-8")))
        assert not missing, f"{rel} ({what}) lacks module-level names the original offered: {missing}"


def test_the_names_are_the_given_helpers_own():
    """Imported from the given helpers, not copies: IMG_SHAPE is utils.py's (299, 299, 3)."""
    text = (REPO_ROOT / "Problem_2/retrain.py").read_text(encoding="utf-8")
    imported = {a.asname or a.name for node in ast.parse(text).body if isinstance(node, ast.ImportFrom)
                and node.module == "utils" for a in node.names}
    assert {"IMG_SHAPE", "maybe_makedirs"} <= imported
