"""Tests of Problem 2's given code (shipped): utils.py and the scripts' input checks.

    pytest tests/problem_2

Images are generated in temporary folders; no trained model or data set is needed.
"""
import os
import socket
from pathlib import Path

import numpy as np
import pytest

from kit import load, make_problem_dir, run_script
from problem_2.p2_support import make_class_folders, smooth_image, write_image

tf = pytest.importorskip("tensorflow")
utils = load(2, "utils")
LABELS = ["cat", "dog", "neg"]


# ---- utils: decoding and normalisation -----------------------------------------------------

def pil_rgb(path):
    from PIL import Image

    with Image.open(path) as img:
        return np.asarray(img.convert("RGB"), np.int32)


def test_normalize_image_maps_pixels_to_minus_one_one():
    x = np.array([[[0, 127.5, 255]]])
    np.testing.assert_allclose(np.asarray(utils.normalize_image(x)), [[[-1, 0, 1]]], atol=1e-6)
    out = utils.normalize_image(tf.constant([[[0, 255, 51]]], tf.uint8))
    assert out.dtype == tf.float32
    np.testing.assert_allclose(np.asarray(out), [[[-1, 1, 51 / 127.5 - 1]]], atol=1e-6)


def test_normalize_resize_image_gives_the_network_input_size():
    img = smooth_image(50, 80)
    out = np.asarray(utils.normalize_resize_image(img, 299))
    assert out.shape == (299, 299, 3) and out.min() >= -1 - 1e-6 and out.max() <= 1 + 1e-6


def test_decode_jpeg_reads_rgb_uint8(tmp_path):
    img = smooth_image(30, 40)
    path = write_image(tmp_path / "a.jpg", img)
    out = utils.decode_jpeg(str(path))
    assert out.dtype == tf.uint8 and tuple(out.shape) == (30, 40, 3)
    assert np.abs(np.asarray(out, np.int32) - pil_rgb(path)).mean() < 2  # an independent decoder


@pytest.mark.parametrize("name, mode", [("gray.jpg", "L"), ("cmyk.jpg", "CMYK"),
                                        ("rgba.png", "RGBA"), ("rgb.png", None)])
def test_decode_jpeg_converts_other_images_to_rgb_with_a_warning(tmp_path, capsys, name, mode):
    img = smooth_image(30, 40)
    path = write_image(tmp_path / name, img, mode=mode)
    out = np.asarray(utils.decode_jpeg(str(path)), np.int32)
    assert out.shape == (30, 40, 3)
    if mode == "L":
        assert np.all(out[..., 0] == out[..., 1]) and np.all(out[..., 1] == out[..., 2])
    elif mode != "CMYK":  # PNG is lossless
        np.testing.assert_array_equal(out, img)
    else:
        assert np.abs(out - pil_rgb(path)).mean() < 4
    err = capsys.readouterr().err
    assert "converted to RGB" in err and name in err


def test_decode_jpeg_missing_or_broken_file_says_so(tmp_path):
    with pytest.raises(utils.InputError, match="image not found"):
        utils.decode_jpeg(str(tmp_path / "nothere.jpg"))
    (tmp_path / "text.jpg").write_text("not an image")
    with pytest.raises(utils.InputError, match="not a readable image"):
        utils.decode_jpeg(str(tmp_path / "text.jpg"))


# ---- utils: image_generator.flow_from_directory ----------------------------------------------

def test_flow_from_directory_order_labels_batches(tmp_path):
    files = make_class_folders(tmp_path, per_class=(2, 3, 1), size=(40, 56))
    write_image(tmp_path / "other" / "x.jpg", smooth_image(40, 56))  # not in classes
    gen = utils.image_generator.flow_from_directory(
        str(tmp_path), target_size=(40, 56), classes=LABELS, batch_size=4, shuffle=False)
    expected = [p.relative_to(tmp_path).as_posix() for lab in LABELS for p in files[lab]]
    assert [Path(f).as_posix() for f in gen.filenames] == expected
    assert gen.samples == 6 and len(gen) == 2
    assert list(gen.classes) == [0, 0, 1, 1, 1, 2]
    assert gen.class_indices == {"cat": 0, "dog": 1, "neg": 2}
    x1, y1 = next(gen)
    x2, y2 = next(gen)
    x3, _ = next(gen)  # starts over, like Keras's DirectoryIterator
    assert x1.shape == (4, 40, 56, 3) and x2.shape == (2, 40, 56, 3) and x1.dtype == np.float32
    np.testing.assert_array_equal(np.vstack([y1, y2]), np.eye(3)[[0, 0, 1, 1, 1, 2]])
    np.testing.assert_array_equal(x3, x1)
    # The images, normalised to [-1, 1] (same size: no resizing involved).
    first = np.asarray(tf.io.decode_jpeg(tf.io.read_file(str(files["cat"][0]))), np.float32)
    np.testing.assert_allclose(x1[0], first / 127.5 - 1, atol=1e-6)


def test_flow_from_directory_resizes_and_shuffles(tmp_path):
    make_class_folders(tmp_path, per_class=(3, 3, 3), size=(40, 56))
    gen = utils.image_generator.flow_from_directory(
        str(tmp_path), target_size=(24, 24), classes=LABELS, batch_size=9, shuffle=True, seed=1,
        interpolation="bilinear")
    x, y = next(gen)
    assert x.shape == (9, 24, 24, 3) and x.min() >= -1 - 1e-6 and x.max() <= 1 + 1e-6
    assert sorted(np.argmax(y, 1)) == [0, 0, 0, 1, 1, 1, 2, 2, 2]


def test_flow_from_directory_converts_other_formats_with_a_warning(tmp_path, capsys):
    make_class_folders(tmp_path, per_class=(1, 1, 1), size=(40, 56))
    write_image(tmp_path / "cat" / "gray.jpg", smooth_image(40, 56), mode="L")
    write_image(tmp_path / "dog" / "cmyk.jpg", smooth_image(40, 56), mode="CMYK")
    write_image(tmp_path / "neg" / "alpha.png", smooth_image(40, 56), mode="RGBA")
    (tmp_path / "neg" / "notes.txt").write_text("not an image")
    (tmp_path / "neg" / ".DS_Store").write_bytes(b"\0")
    gen = utils.image_generator.flow_from_directory(
        str(tmp_path), target_size=(40, 56), classes=LABELS, batch_size=6, shuffle=False)
    assert gen.samples == 6
    x, _ = next(gen)
    assert x.shape == (6, 40, 56, 3)
    err = capsys.readouterr().err
    for name in ["gray.jpg", "cmyk.jpg", "alpha.png"]:
        assert name in err, f"the warning must name {name}:\n{err}"
    assert "notes.txt" in err and "ignored" in err and ".DS_Store" not in err


def test_flow_from_directory_bad_folders_say_what_is_wrong(tmp_path):
    flow = utils.image_generator.flow_from_directory
    with pytest.raises(utils.InputError, match="image folder not found"):
        flow(str(tmp_path / "missing"), classes=LABELS)
    make_class_folders(tmp_path / "a", per_class=(1, 1), labels=("cat", "dog"))
    with pytest.raises(utils.InputError, match="class folder not found.*neg"):
        flow(str(tmp_path / "a"), classes=LABELS)
    (tmp_path / "a" / "neg").mkdir()
    with pytest.raises(utils.InputError, match="holds no images"):
        flow(str(tmp_path / "a"), classes=LABELS)


def test_flow_from_directory_names_a_file_that_does_not_decode(tmp_path):
    make_class_folders(tmp_path, per_class=(1, 1, 1), size=(40, 56))
    good = (tmp_path / "cat" / "cat_00.jpg").read_bytes()
    (tmp_path / "dog" / "truncated.jpg").write_bytes(good[: len(good) // 3])
    with pytest.raises(utils.InputError, match="truncated.jpg"):
        gen = utils.image_generator.flow_from_directory(
            str(tmp_path), target_size=(40, 56), classes=LABELS, batch_size=4, shuffle=False)
        next(gen)


def test_load_trained_model_says_run_retrain_first(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(utils.InputError, match="run retrain.py first"):
        utils.load_trained_model()


# ---- the scripts' command lines (given code in the graded files) --------------------------

def exit_message(excinfo):
    return str(excinfo.value.code)


def test_detect_command_line_errors(tmp_path, monkeypatch, capsys):
    detect = load(2, "detect")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        detect.main(["--scheme", "conv"])
    assert e.value.code == 2 and "--image" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        detect.main(["--scheme", "sliding", "--image", "x.jpg"])
    assert e.value.code == 2 and "invalid choice" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        detect.main(["--scheme", "conv", "--image", "nothere.jpg"])
    assert "image not found: nothere.jpg" in exit_message(e)
    write_image(tmp_path / "img.jpg", smooth_image(30, 40))
    with pytest.raises(SystemExit) as e:
        detect.main(["--scheme", "brute", "--image", "img.jpg"])
    assert "run retrain.py first" in exit_message(e)


def test_classify_without_a_model_says_run_retrain_first(tmp_path, monkeypatch):
    classify = load(2, "classify")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        classify.main(["--test_image_dir", "datasets/test/"])
    assert "run retrain.py first" in exit_message(e)


def test_retrain_command_line_errors(tmp_path, monkeypatch, capsys):
    retrain = load(2, "retrain")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        retrain.main(["--image_dir", "datasets/train", "--weights", "none"])
    assert "image folder not found: datasets/train" in exit_message(e)
    make_class_folders(tmp_path / "datasets" / "train", per_class=(1, 1, 1), size=(40, 56))
    with pytest.raises(SystemExit) as e:
        retrain.main(["--image_dir", "datasets/train", "--weights", "missing.h5"])
    assert "weights file not found: missing.h5" in exit_message(e)
    with pytest.raises(SystemExit) as e:
        retrain.main(["--steps", "0"])
    assert e.value.code == 2 and "--steps" in capsys.readouterr().err


def test_retrain_offline_names_the_options(monkeypatch):
    """No network: the ImageNet download fails with a message that names what to do."""
    retrain = load(2, "retrain")
    home = Path(os.environ.get("KERAS_HOME", Path.home() / ".keras"))
    if (home / "models" / retrain.WEIGHTS_FILE).exists():
        pytest.skip("the ImageNet weights are cached here: nothing to download")

    def no_network(*args, **kwargs):
        raise socket.gaierror(-2, "Name or service not known")

    monkeypatch.setattr(socket, "getaddrinfo", no_network)
    with pytest.raises(retrain.InputError) as e:
        retrain.create_base_model("imagenet")
    message = str(e.value)
    assert "could not download" in message
    assert "--weights none" in message and "near chance" in message
    assert f"--weights path/to/{retrain.WEIGHTS_FILE}" in message


def test_a_bad_command_prints_a_message_not_a_traceback(tmp_path):
    workdir = make_problem_dir(tmp_path, 2)
    result = run_script(workdir, ["detect.py", "--scheme", "conv", "--image", "nothere.jpg"],
                        timeout=120)
    assert result.returncode != 0
    assert "error: image not found: nothere.jpg" in result.stderr
    assert "Traceback" not in result.stderr
