"""hog_visualization.ipynb runs top to bottom headless, before and after training.

The notebook runs in a copy of Problem_1 on a tiny data set made here, with a stand-in for the
trained model (svm_tf.SVM with known weights, saved as `python svm_tf.py --type hog` does).
The notebook needs nothing of the graded code: it builds the SVM without calling it, so it runs
on the starter kit as well, and on a notebook the student has executed and saved (as the handout
asks). That the committed notebook carries no outputs is an instructor check:
dev/tests/test_notebook_clean.py.
"""
import numpy as np
import pytest

from kit import load, make_problem_dir



def notebook_modules():
    """(nbformat, nbclient), imported by the tests that run the notebook: at module level their
    import (seconds) would be paid by every collection of tests/problem_1, a grading's too."""
    return pytest.importorskip("nbformat"), pytest.importorskip("nbclient")

KEYS = ("train_pos", "train_neg", "eval_pos", "eval_neg", "test_pos", "test_neg")


def write_tiny_dataset(path, n=3):
    rng = np.random.default_rng(0)
    np.savez(path, **{k: rng.integers(0, 256, (n, 128, 64, 3), dtype=np.uint8) for k in KEYS})


def save_with_outputs(path):
    """The notebook as a student saves it after running it: outputs and counts in every cell."""
    nbformat = notebook_modules()[0]
    nb = nbformat.read(path, as_version=4)
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            cell.execution_count = i
            cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text="old output\n")]
    nbformat.write(nb, path)


def execute(problem_dir):
    nbformat, nbclient = notebook_modules()
    nb = nbformat.read(problem_dir / "hog_visualization.ipynb", as_version=4)
    client = nbclient.NotebookClient(nb, timeout=120, kernel_name="python3",
                                     resources={"metadata": {"path": str(problem_dir)}})
    client.execute()
    return nb


def text_of(nb):
    """Everything the cells printed or returned, and how many figures they drew."""
    texts, figures = [], 0
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            if out.get("output_type") == "stream":
                texts.append(out["text"])
            elif out.get("output_type") in ("execute_result", "display_data"):
                figures += "image/png" in out.get("data", {})
                texts.append(out.get("data", {}).get("text/plain", ""))
    return "\n".join(texts), figures


@pytest.mark.slow
def test_notebook_runs_before_and_after_training(tmp_path, monkeypatch):
    problem = make_problem_dir(tmp_path, 1)
    save_with_outputs(problem / "hog_visualization.ipynb")  # as saved by a student: must not matter
    # Static figures only: executing widget cells can stall nbclient (jupyter/nbclient#312);
    # the static cells call the same functions the sliders do.
    monkeypatch.setenv("HOG_NO_WIDGETS", "1")

    # Before training: the data set comes from HOG_DATA; the SVM cells say what to run.
    write_tiny_dataset(tmp_path / "elsewhere.npz")
    monkeypatch.setenv("HOG_DATA", str(tmp_path / "elsewhere.npz"))
    text, figures = text_of(execute(problem))
    assert "run `python svm_tf.py --type hog` first" in text
    assert "Sliders off" in text
    assert figures >= 2, "the static cells draw the data set and its HOG"

    # After training: the default pedestrian_dataset.npz and a saved model.
    monkeypatch.delenv("HOG_DATA")
    write_tiny_dataset(problem / "pedestrian_dataset.npz")
    svm_tf = load(1, "svm_tf")  # the same SVM class the notebook loads the weights into
    model = svm_tf.SVM(dim=1152)
    model.build((None, 1152))  # not model(x): that would run SVM.call, a graded part
    model.W.assign(np.linspace(-1, 1, 1152, dtype=np.float32).reshape(1152, 1))
    (problem / "hog_model").mkdir()
    model.save_weights(str(problem / "hog_model" / "svm.weights.h5"))
    np.save(problem / "hog_misclass_idx.npy", np.array([1, 4]))
    text, figures = text_of(execute(problem))
    assert "run `python svm_tf.py --type hog` first" not in text
    assert "Loaded the trained SVM" in text and "576 positive, 576 negative" in text
    assert "2 of 6 test images misclassified" in text
    assert figures >= 4, "data set, HOG, SVM-weighted HOG and misclassified images"


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_nbconvert_execute_without_a_display_never_waits_on_widgets(tmp_path):
    """`jupyter nbconvert --execute hog_visualization.ipynb` on a machine without a display and
    without HOG_NO_WIDGETS: no front end would draw the sliders, so the notebook turns them off
    by itself and runs to its end."""
    nbformat = notebook_modules()[0]
    import subprocess
    import sys

    import kit

    problem = make_problem_dir(tmp_path, 1)
    write_tiny_dataset(problem / "pedestrian_dataset.npz")
    env = kit.script_env()
    env.pop("HOG_NO_WIDGETS", None)
    env.pop("HOG_DATA", None)
    result = subprocess.run(
        [sys.executable, "-m", "nbconvert", "--to", "notebook", "--execute", "--output", "ran.ipynb",
         "--ExecutePreprocessor.timeout=300", "hog_visualization.ipynb"],
        cwd=problem, env=env, capture_output=True, text=True, timeout=380)
    assert result.returncode == 0, result.stderr[-3000:]
    text, figures = text_of(nbformat.read(problem / "ran.ipynb", as_version=4))
    assert "Sliders off" in text and "no live notebook" in text
    assert figures >= 2, "the static cells draw the data set and its HOG"
