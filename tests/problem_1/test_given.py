"""Tests of Problem 1's given code: data generators, data set checks, command line."""
import numpy as np
import pytest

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


def test_missing_data_set_stops_cleanly_and_writes_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        svm_tf.main(["--type", "hog"])
    assert "pedestrian data set not found" in str(exc.value.code)
    assert "Problem_1 folder" in str(exc.value.code)
    (tmp_path / "junk.npz").write_bytes(b"not a zip file")
    with pytest.raises(SystemExit) as exc:
        svm_tf.main(["--type", "hog", "--data", "junk.npz"])
    assert "not a readable .npz" in str(exc.value.code)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["junk.npz"]


def test_a_part_left_to_do_is_named_not_a_traceback(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)

    def stub(*args, **kwargs):
        raise NotImplementedError("Problem 1 (ii): implement SVM.call")
    monkeypatch.setattr(svm_tf, "svm", stub)
    with pytest.raises(SystemExit) as exc:
        svm_tf.main(["--type", "linear"])
    assert "Problem 1 (ii): implement SVM.call" in str(exc.value.code)
