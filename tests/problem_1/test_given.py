"""Tests of Problem 1's given code: data generators, data set checks, command line, messages."""
import numpy as np
import pytest

import kit
from kit import load

utils = load(1, "utils")
svm_tf = load(1, "svm_tf")


def test_linear_blobs():
    np.random.seed(0)
    x, y = utils.generate_data_lin(1000)
    assert x.shape == (1000, 2) and y.shape == (1000, 1)
    assert set(np.unique(y)) == {-1.0, 1.0}
    for label, centre in ((1.0, 1.0), (-1.0, -1.0)):
        blob = x[y.ravel() == label]
        np.testing.assert_allclose(blob.mean(axis=0), [centre, centre], atol=0.03)
        np.testing.assert_allclose(blob.std(axis=0), [0.2, 0.2], atol=0.02)


def test_non_linear_labels_follow_the_quadratic_form():
    np.random.seed(1)
    x, y = utils.generate_data_non_lin(4000)
    w = np.array([0.0, 0.01, 0.1, -0.04, 0.09, 0.02])
    f = np.stack([np.ones(len(x)), x[:, 0], x[:, 1], x[:, 0] ** 2, x[:, 1] ** 2, x[:, 0] * x[:, 1]], 1)
    agree = np.mean(np.sign(f @ w) == y.ravel())
    assert 0.9 < agree < 1.0  # the labels carry noise of std 0.02


def test_basis_data_sets():
    np.random.seed(2)
    x, y = utils.generate_data_basis("circle", 2000)
    np.testing.assert_allclose(np.linalg.norm(x, axis=1), 1.0, atol=0.1)
    np.testing.assert_array_equal(y.ravel(), np.where(x[:, 0] * x[:, 1] >= 0, 1.0, -1.0))
    x, y = utils.generate_data_basis("inner_circle", 2000)
    r = np.linalg.norm(x, axis=1)
    assert r[y.ravel() == 1].mean() < 0.4 < r[y.ravel() == -1].mean()
    x, y = utils.generate_data_basis("moons", 500)
    assert x.shape == (500, 2) and set(np.unique(y)) == {-1.0, 1.0}
    with pytest.raises(ValueError, match="circle"):
        utils.generate_data_basis("square", 10)


@pytest.mark.parametrize("argv, message", [
    (["--type", "bogus"], "invalid choice: 'bogus'"),
    (["--feature", "fancy"], "invalid choice: 'fancy'"),
])
def test_cli_rejects_unknown_choices(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        svm_tf.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "choose from" in err


def write_npz(path, **overrides):
    rng = np.random.default_rng(0)
    arrays = {k: rng.integers(0, 255, size=(2, 128, 64, 3), dtype=np.uint8)
              for k in svm_tf.DATASET_KEYS}
    arrays.update(overrides)
    arrays = {k: v for k, v in arrays.items() if v is not None}
    np.savez(path, **arrays)


@pytest.mark.parametrize("overrides, message", [
    ({"eval_neg": None}, "lacks the arrays ['eval_neg']"),
    ({"test_pos": np.zeros((2, 64, 64, 3), np.uint8)}, "test_pos has shape (2, 64, 64, 3)"),
    ({"train_pos": np.zeros((2, 128, 64, 3), np.float32)}, "dtype float32"),
])
def test_malformed_data_set_is_explained(tmp_path, overrides, message):
    write_npz(tmp_path / "bad.npz", **overrides)
    with pytest.raises(ValueError) as exc:
        svm_tf.load_pedestrian_dataset(str(tmp_path / "bad.npz"))
    assert message in str(exc.value)


def test_missing_data_set_stops_cleanly_and_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        svm_tf.main(["--type", "hog", "--data", str(tmp_path / "nowhere.npz")])
    assert "pedestrian data set not found" in str(exc.value.code)
    assert "Problem_1 folder" in str(exc.value.code)
    (tmp_path / "junk.npz").write_bytes(b"not a zip file")
    with pytest.raises(SystemExit) as exc:
        svm_tf.main(["--type", "hog", "--data", "junk.npz"])
    assert "not a readable .npz" in str(exc.value.code)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["junk.npz"]


def test_default_data_path_is_the_problem_folder_not_the_current_one():
    """`--type hog` looks for Problem_1/pedestrian_dataset.npz wherever it is started from."""
    assert svm_tf.HERE == kit.kit_root() / "Problem_1"
    assert svm_tf.DATA_PATH == svm_tf.HERE / "pedestrian_dataset.npz"
    assert svm_tf.get_hog_data.__defaults__ == (svm_tf.DATA_PATH,)
    assert svm_tf.load_pedestrian_dataset.__defaults__ == (svm_tf.DATA_PATH,)


STUB = "Problem 1 (ii): implement svm.train_step"


def run_raising(monkeypatch, exc, traced=False):
    """main() with run() replaced by one that raises exc (inside a tf.function if traced)."""
    tf = pytest.importorskip("tensorflow")

    def fake_run(args):
        if traced:
            @tf.function
            def step():
                raise exc
            step()
        raise exc
    monkeypatch.setattr(svm_tf, "run", fake_run)
    return svm_tf.main(["--type", "linear"])


@pytest.mark.parametrize("traced", [False, True], ids=["eager", "in-tf.function"])
def test_a_part_left_to_do_is_named_in_one_line(monkeypatch, traced):
    # In a tf.function (train_step, eval_step) TensorFlow wraps the stub's message in its
    # "in user code:" report; the student must still see the one clean line.
    with pytest.raises(SystemExit) as exc:
        run_raising(monkeypatch, NotImplementedError(STUB), traced)
    message = str(exc.value.code)
    assert message == f"svm_tf.py: {STUB} (fill in its region in svm_tf.py)", message


def test_a_part_left_to_do_in_params_is_named(monkeypatch):
    stub = "Problem 1 (ii): set ['lr', 'lam'] in svm()'s params"
    with pytest.raises(SystemExit) as exc:
        run_raising(monkeypatch, NotImplementedError(stub))
    assert str(exc.value.code) == f"svm_tf.py: {stub} (fill in its region in svm_tf.py)"


def test_tensorflows_own_not_implemented_error_keeps_its_traceback(monkeypatch):
    # A numpy call on a symbolic tensor inside loss: the student's bug, not a stub.
    error = NotImplementedError("Cannot convert a symbolic tf.Tensor (sub:0) to a numpy array.")
    with pytest.raises(NotImplementedError, match="symbolic tf.Tensor"):
        run_raising(monkeypatch, error, traced=True)


def test_an_error_in_get_hog_data_keeps_its_traceback(tmp_path, monkeypatch):
    """A ValueError raised by the student's get_hog_data is a bug with a file and a line, not a
    bad data file; a malformed data file stops with one line."""
    def broken(path):
        raise ValueError("all the input array dimensions except for the concatenation axis must match")
    monkeypatch.setattr(svm_tf, "get_hog_data", broken)
    with pytest.raises(ValueError, match="concatenation axis"):
        svm_tf.main(["--type", "hog"])

    def bad_file(path):
        raise svm_tf.DataSetError("'x.npz' lacks the arrays ['eval_neg']")
    monkeypatch.setattr(svm_tf, "get_hog_data", bad_file)
    with pytest.raises(SystemExit) as exc:
        svm_tf.main(["--type", "hog"])
    assert "lacks the arrays" in str(exc.value.code)


DRIVER = """
import sys
import numpy as np
sys.path.insert(0, sys.argv[1])
import svm_tf

# Stand-ins for the graded parts: this test is about where the given code reads and writes.
def fake_svm(data, basis_function=None, epochs=10, ret_dec_p=False):
    y = np.where(np.asarray(data["x_pred"])[:, :1] > 0, 1.0, -1.0)
    return (y, 1.0, 0.0) if ret_dec_p else y

def fake_get_hog_data(path=svm_tf.DATA_PATH):
    d = svm_tf.load_pedestrian_dataset(path)
    n = len(d["test_pos"]) + len(d["test_neg"])
    x = np.ones((n, 2))
    return (x, np.ones((n, 1))), (x, np.ones((n, 1))), (x, np.ones((n, 1)))

svm_tf.svm, svm_tf.get_hog_data = fake_svm, fake_get_hog_data
for args in sys.argv[2:]:
    svm_tf.main(args.split())
"""


@pytest.mark.slow  # a whole-script run in a fresh process (TensorFlow start-up)
def test_outputs_land_in_the_kit_from_any_folder(tmp_path):
    """From another folder, plots go to <kit>/plots, hog outputs to <kit>/Problem_1 and the data
    set is found in <kit>/Problem_1, as when the script is run from inside Problem_1."""
    from kit import make_problem_dir, run_script
    problem = make_problem_dir(tmp_path / "kit", 1)
    rng = np.random.default_rng(0)
    np.savez(problem / "pedestrian_dataset.npz",
             **{k: rng.integers(0, 255, (2, 128, 64, 3), dtype=np.uint8) for k in svm_tf.DATASET_KEYS})
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "driver.py").write_text(DRIVER)
    runs = ["--type linear", "--type circle", "--type hog"]
    proc = run_script(elsewhere, ["driver.py", problem, *runs], timeout=120)
    assert proc.returncode == 0, f"svm_tf.py {runs} from another folder failed:\n{proc.stderr[-2000:]}"
    assert sorted(p.name for p in (tmp_path / "kit" / "plots").iterdir()) == \
        ["svm_basis_circle_identity.png", "svm_linear.png"]
    assert (problem / "hog_misclass_idx.npy").is_file()
    assert sorted(p.name for p in elsewhere.iterdir()) == ["driver.py"], "nothing may land in the current folder"
    assert "../plots/svm_linear.png" not in proc.stdout


def test_svm_reports_a_stub_traced_in_its_training_loop_in_one_line(monkeypatch):
    """A stub raised while TensorFlow traces train_step (here: loss) comes out of svm() as the
    stub's own message, not wrapped in TensorFlow's "in user code:" report."""
    def stub(*args, **kwargs):
        raise NotImplementedError("Problem 1 (ii): implement loss")
    monkeypatch.setattr(svm_tf, "loss", stub)
    np.random.seed(0)
    x, y = utils.generate_data_lin(64)
    data = {"x_train": x, "y_train": y, "x_eval": x, "y_eval": y, "x_pred": x, "name": "test"}
    with pytest.raises(NotImplementedError) as exc:
        svm_tf.svm(data, epochs=1)
    message = str(exc.value)
    # The starter stops earlier, at SVM.call (then loss, then its empty params): one line as well.
    assert utils.STUB_RE.fullmatch(message), f"not one clean line: {message[:300]!r}"


@pytest.mark.slow  # a fresh process (TensorFlow start-up)
def test_start_up_is_quiet(tmp_path):
    """svm_tf.py silences TensorFlow's start-up lines itself (before importing it)."""
    import subprocess
    import sys
    from kit import make_problem_dir, script_env
    problem = make_problem_dir(tmp_path, 1)
    env = {k: v for k, v in script_env().items() if k not in ("TF_CPP_MIN_LOG_LEVEL", "TF_ENABLE_ONEDNN_OPTS")}
    proc = subprocess.run([sys.executable, "svm_tf.py", "--help"], cwd=problem, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and "--type" in proc.stdout, proc.stderr[-2000:]
    noisy = [ln for ln in proc.stderr.splitlines() if "oneDNN" in ln or "cpu_feature_guard" in ln]
    assert not noisy, "TensorFlow's start-up lines are printed:\n" + "\n".join(noisy)
