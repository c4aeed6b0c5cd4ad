"""Tests of Problem 2's given code (shipped): utils.py and the scripts' input checks.

    pytest tests/problem_2

Images are generated in temporary folders; no trained model or data set is needed.
"""
import os
import socket
from pathlib import Path

import numpy as np
import PIL.Image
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
    with pytest.raises(utils.InputError, match="truncated.jpg") as e:
        gen = utils.image_generator.flow_from_directory(
            str(tmp_path), target_size=(40, 56), classes=LABELS, batch_size=4, shuffle=False)
        next(gen)
    message = str(e.value)
    assert "truncated" in message and "\n" not in message and "{{" not in message, (
        f"one line naming the file and the problem, no TensorFlow op dump: {message!r}")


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
    monkeypatch.setattr(detect, "PROBLEM_DIR", str(tmp_path))  # no trained model there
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
    monkeypatch.setattr(classify, "PROBLEM_DIR", str(tmp_path))  # no trained model there
    make_class_folders(tmp_path / "datasets" / "test", per_class=(1, 1, 1), size=(40, 56))
    with pytest.raises(SystemExit) as e:
        classify.main(["--test_image_dir", "datasets/test/"])
    assert "run retrain.py first" in exit_message(e)


def test_retrain_command_line_errors(tmp_path, monkeypatch, capsys):
    retrain = load(2, "retrain")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(retrain, "PROBLEM_DIR", str(tmp_path))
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


def skip_unless_this_kits_retrain(retrain):
    if not hasattr(retrain, "retrain_args"):  # an earlier kit's given code, in the submission
        pytest.skip("retrain.py holds an earlier kit's given code (its own argument parsing)")


@pytest.mark.parametrize("script, bad", [("retrain", ["--steps", "0"]), ("classify", ["--nope"]),
                                         ("detect", ["--scheme", "x", "--image", "a.jpg"])])
def test_help_answers_before_tensorflow_loads(tmp_path, script, bad):
    """`python retrain.py --help` (or a wrong option; the same for classify.py and detect.py)
    answers at once: arguments are parsed before TensorFlow is imported (here, importing it fails)."""
    import subprocess
    import sys

    import kit

    workdir = make_problem_dir(tmp_path, 2)
    text = (workdir / f"{script}.py").read_text(encoding="utf-8")
    if f"{script}_args()" not in text.split("import utils")[0]:  # an earlier kit's given code
        pytest.skip(f"{script}.py holds an earlier kit's given code (it parses its arguments later)")
    blocker = tmp_path / "blocked" / "tensorflow"
    blocker.mkdir(parents=True)
    (blocker / "__init__.py").write_text("raise ImportError('TensorFlow imported')\n")
    env = dict(kit.script_env(), PYTHONPATH=str(blocker.parent))
    for argv, code, out in [(["--help"], 0, "usage:"), (bad, 2, bad[0])]:
        result = subprocess.run([sys.executable, f"{script}.py", *argv], cwd=workdir, env=env,
                                capture_output=True, text=True, timeout=120)
        assert result.returncode == code and out in result.stdout + result.stderr, (
            f"{script}.py {' '.join(argv)}: exit {result.returncode}\n{result.stderr[-1000:]}")
        assert "TensorFlow imported" not in result.stderr


def test_a_part_left_to_do_ends_a_script_with_one_line(tmp_path, monkeypatch, capsys):
    """The starter's `python retrain.py --weights none`: one line naming the part, no traceback
    and no Inception-v3 summary before it; TensorFlow's own NotImplementedError keeps its traceback."""
    from problem_2.p2_support import tiny_base

    retrain = load(2, "retrain")
    skip_unless_this_kits_retrain(retrain)
    base = tiny_base(filters=4)

    def stub(model, img_dir, img_size):
        raise NotImplementedError("Problem 2 (i): implement get_bottleneck_dataset")

    monkeypatch.setattr(retrain, "PROBLEM_DIR", str(tmp_path))
    monkeypatch.setattr(retrain, "create_base_model", lambda weights=None: base)
    monkeypatch.setattr(retrain, "get_bottleneck_dataset", stub)
    make_class_folders(tmp_path / "datasets" / "train", per_class=(1, 1, 1), size=(40, 56))
    with pytest.raises(SystemExit) as e:
        retrain.main(["--weights", "none"])
    assert exit_message(e) == ("retrain.py: Problem 2 (i): implement get_bottleneck_dataset "
                               "(fill in its region in retrain.py)")
    assert "Total params" not in capsys.readouterr().out, "the model summary came before the stub"
    with pytest.raises(NotImplementedError, match="symbolic"):
        with utils.script_errors("detect.py"):
            raise NotImplementedError("Cannot convert a symbolic tf.Tensor to a numpy array.")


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


def test_a_bad_command_prints_one_line_not_a_traceback(tmp_path):
    """Also: TensorFlow's start-up lines are silenced (nothing else on stderr)."""
    workdir = make_problem_dir(tmp_path, 2)
    good = write_image(workdir / "good.jpg", smooth_image(120, 160)).read_bytes()
    (workdir / "cut.jpg").write_bytes(good[: len(good) // 2])
    for image, expected in [("nothere.jpg", "error: image not found: nothere.jpg"),
                            ("cut.jpg", "error: cut.jpg is truncated or corrupt")]:
        result = run_script(workdir, ["detect.py", "--scheme", "conv", "--image", image],
                            timeout=120)
        lines = result.stderr.strip().splitlines()
        assert result.returncode != 0
        assert len(lines) == 1 and lines[0].startswith(expected), (
            f"`detect.py --image {image}` must print one line starting with {expected!r}; "
            f"stderr was:\n{result.stderr}")


# ---- where the data goes; folder arguments checked before any model -------------------------

def no_model(*args, **kwargs):
    pytest.fail("a model was built or loaded before the folder arguments were checked")


@pytest.fixture
def scripts(tmp_path, monkeypatch):
    """The three scripts, with their folder (PROBLEM_DIR) at tmp_path/kit/Problem_2 and the
    current folder tmp_path/kit; building or loading a model fails the test."""
    problem = tmp_path / "kit" / "Problem_2"
    problem.mkdir(parents=True)
    monkeypatch.chdir(tmp_path / "kit")
    mods = {name: load(2, name) for name in ("retrain", "classify", "detect")}
    for mod in mods.values():
        monkeypatch.setattr(mod, "PROBLEM_DIR", str(problem))
    monkeypatch.setattr(mods["retrain"], "create_base_model", no_model)
    monkeypatch.setattr(mods["classify"], "load_trained_model", no_model)
    monkeypatch.setattr(mods["detect"], "load_trained_model", no_model)
    return mods, problem


def test_missing_datasets_folder_says_where_to_unpack_the_zip(scripts):
    mods, problem = scripts
    for name, argv in [("retrain", ["--weights", "none"]), ("classify", []),
                       ("retrain", ["--image_dir", "Problem_2/datasets/train"])]:
        with pytest.raises(SystemExit) as e:
            mods[name].main(argv)
        message = exit_message(e)
        assert "P4_cats_and_dogs.zip" in message and "Problem_2/datasets/" in message, (
            f"{name}.py {' '.join(argv)} without datasets/: {message}")
    # The default folder is named as the student can find it from the current folder.
    with pytest.raises(SystemExit) as e:
        mods["classify"].main([])
    assert "image folder not found: " + os.path.join("Problem_2", "datasets", "test") \
        in exit_message(e)


@pytest.mark.parametrize("argv, expected", [
    (["--image_dir", "datasets"], "pass --image_dir " + os.path.join("datasets", "train")),
    (["--image_dir", "datasets/train/cat"], "pass the folder that holds cat/, dog/, neg/: "
                                           "--image_dir datasets/train"),
    (["--image_dir", "datasets/train/cat/cat_00.jpg"], "is a file, not a folder"),
    (["--image_dir", "datasets/trian"], "image folder not found: datasets/trian (pass"),
    (["--image_dir", "datasets/test"], "holds no images"),
    (["--image_dir", "datasets/bad"], "is truncated or corrupt"),
])
def test_retrain_checks_its_folder_before_building_inception(scripts, tmp_path, argv, expected):
    mods, _ = scripts
    data = tmp_path / "kit" / "datasets"
    make_class_folders(data / "train", per_class=(1, 1, 1), size=(40, 56))
    make_class_folders(data / "test", per_class=(1, 1, 0), size=(40, 56))
    (data / "test" / "neg").mkdir()
    make_class_folders(data / "bad", per_class=(1, 1, 1), size=(40, 56))
    good = (data / "bad" / "dog" / "dog_00.jpg").read_bytes()
    (data / "bad" / "dog" / "dog_00.jpg").write_bytes(good[: len(good) // 2])
    with pytest.raises(SystemExit) as e:
        mods["retrain"].main(argv + ["--weights", "none"])
    message = exit_message(e)
    assert expected in message and "\n" not in message, f"retrain.py {' '.join(argv)}: {message}"


def test_classify_and_detect_check_their_paths_before_loading_the_model(scripts, tmp_path):
    mods, _ = scripts
    make_class_folders(tmp_path / "kit" / "datasets" / "test", per_class=(1, 1, 1), size=(40, 56))
    cases = [("classify", ["--test_image_dir", "datasets/tset"], "image folder not found"),
             ("classify", ["--test_image_dir", "datasets"], "--test_image_dir "
              + os.path.join("datasets", "test")),
             ("detect", ["--scheme", "conv", "--image", "datasets/test"],
              "datasets/test is a folder, not an image"),
             ("detect", ["--scheme", "brute", "--image", "datasets/nothere.jpg"],
              "image not found: datasets/nothere.jpg")]
    for name, argv, expected in cases:
        with pytest.raises(SystemExit) as e:
            mods[name].main(argv)
        assert expected in exit_message(e), f"{name}.py {' '.join(argv)}: {exit_message(e)}"


# ---- paths: the handout's are relative to Problem_2, the user's to the current folder ------

def test_scripts_write_beside_themselves_from_any_folder(scripts, tmp_path, monkeypatch):
    mods, problem = scripts
    kit = tmp_path / "kit"
    write_image(problem / "img.jpg", smooth_image(60, 80))
    make_class_folders(problem / "datasets" / "train", per_class=(1, 1, 1), size=(40, 56))
    make_class_folders(kit / "mine", per_class=(1, 1, 1), size=(40, 56))
    seen = []
    monkeypatch.setattr(mods["retrain"], "retrain", lambda image_dir, weights, steps: seen.append(
        (os.getcwd(), image_dir, weights, steps)))
    monkeypatch.setattr(mods["detect"], "load_trained_model", lambda: "model")
    monkeypatch.setattr(mods["detect"], "compute_convolutional_KxK_classification",
                        lambda model, image: np.full((8, 8, 3), 1 / 3))
    untrained_model_dir(problem)  # a --weights none model: the plots must say so

    for cwd, image in [(kit, "Problem_2/img.jpg"), (problem, "img.jpg")]:
        monkeypatch.chdir(cwd)
        mods["retrain"].main(["--weights", "none", "--steps", "7"])  # default --image_dir
        mods["retrain"].main(["--image_dir", "../mine" if cwd == problem else "mine",
                              "--weights", "none", "--steps", "3"])
        mods["detect"].main(["--scheme", "conv", "--image", image])
        assert os.getcwd() == str(cwd), "main() must go back to the folder it started in"
        for name in ("detect.png", "detect_conv.png"):
            plot = tmp_path / "kit" / "plots" / name
            assert plot.is_file(), f"run from {cwd}: {name} must go to ../plots/ of Problem_2"
            with PIL.Image.open(plot) as png:  # where tools/make_writeup.py reads it
                assert "UNTRAINED" in png.text.get("Warning", ""), "--weights none: the PNG says so"
            plot.unlink()
    assert not (tmp_path / "plots").exists()
    expected = [(str(problem), str(problem / "datasets" / "train"), None, 7),
                (str(problem), str(kit / "mine"), None, 3)]
    assert seen == expected * 2, "retrain() runs in Problem_2 with absolute image folders"


# ---- an untrained backbone says so ----------------------------------------------------------

def untrained_model_dir(problem):
    (problem / "trained_models").mkdir(parents=True, exist_ok=True)
    (problem / "trained_models" / "trained.keras").write_bytes(b"")
    (problem / "trained_models" / "trained.json").write_text(
        '{"weights": "none", "untrained_backbone": true}')


def capture_figures(monkeypatch):
    import matplotlib.pyplot as plt

    figures = []
    monkeypatch.setattr(plt, "savefig", lambda path, *a, **k: figures.append((path, plt.gcf())))
    monkeypatch.setattr(plt, "close", lambda *a: None)
    return figures


def test_detection_maps_share_one_fixed_scale_and_say_untrained(scripts, tmp_path, monkeypatch):
    mods, problem = scripts
    detect = mods["detect"]
    untrained_model_dir(problem)
    monkeypatch.setattr(detect, "load_trained_model", lambda: "model")
    near_equal = 1 / 3 + np.random.default_rng(0).uniform(-0.0012, 0.0012, (8, 8, 3))
    monkeypatch.setattr(detect, "compute_convolutional_KxK_classification",
                        lambda model, image: near_equal)
    write_image(problem / "img.jpg", smooth_image(300, 400))
    figures = capture_figures(monkeypatch)
    detect.main(["--scheme", "conv", "--image", "Problem_2/img.jpg"])
    assert [path for path, _ in figures] == ["../plots/detect.png", "../plots/detect_conv.png"], \
        "the handout's plot, and the scheme's own copy for the write-up"
    fig = figures[0][1]
    maps = [ax for ax in fig.axes if ax.images and ax.get_title().endswith("probability")]
    assert len(maps) == 3
    for ax in maps:
        assert ax.images[0].get_clim() == (0.0, 1.0), "every map on the fixed 0-1 scale"
    colorbars = [ax for ax in fig.axes if ax not in maps and not ax.get_title() and not
                 (ax.images and ax.images[0].get_array().ndim == 3)]
    assert len(colorbars) == 1, f"one shared colour bar, got {len(colorbars)}"
    assert "UNTRAINED" in fig._suptitle.get_text(), "the figure must say the backbone is untrained"
    # Nothing overlaps: the panels with their tick labels, and the colour bar.
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = [ax.get_tightbbox(renderer) for ax in fig.axes]
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            overlap = boxes[i].intersection(boxes[i], boxes[j])
            assert overlap is None or overlap.width * overlap.height < 1, (
                f"panels {i} and {j} (with their tick labels) overlap")


def test_saliency_figure_and_classify_printout_say_untrained(scripts, monkeypatch, capsys):
    mods, problem = scripts
    untrained_model_dir(problem)
    write_image(problem / "img.jpg", smooth_image(60, 80))
    detect = mods["detect"]
    monkeypatch.setattr(detect, "load_trained_model", lambda: "model")

    def fake_saliency(model, image_path):  # (the region is the student's) any given plot
        detect.plot_classification(image_path, np.full((2, 2, 3), 1 / 3))

    monkeypatch.setattr(detect, "compute_and_plot_saliency", fake_saliency)
    figures = capture_figures(monkeypatch)
    detect.main(["--scheme", "saliency", "--image", "Problem_2/img.jpg"])
    assert "UNTRAINED" in figures[0][1]._suptitle.get_text()

    classify = mods["classify"]
    make_class_folders(problem / "datasets" / "test", per_class=(1, 1, 1), size=(40, 56))
    monkeypatch.setattr(classify, "load_trained_model", lambda: "model")
    monkeypatch.setattr(classify, "classify", lambda model, d: print("Accuracy: 33%"))
    classify.main([])
    out = capsys.readouterr().out
    assert "Accuracy: 33%" in out and "UNTRAINED BACKBONE" in out.split("Accuracy")[1], out


def test_a_trained_model_says_nothing(tmp_path):
    untrained_model_dir(tmp_path)
    model = str(tmp_path / "trained_models" / "trained.keras")
    assert "UNTRAINED" in utils.untrained_note(model)
    (tmp_path / "trained_models" / "trained.json").write_text(
        '{"weights": "imagenet", "untrained_backbone": false}')
    assert utils.untrained_note(model) is None
    (tmp_path / "trained_models" / "trained.json").unlink()
    assert utils.untrained_note(model) is None


# ---- the bottleneck cache (given code around get_bottleneck_dataset) -------------------------

def counting_extractor(calls):
    """A get_bottleneck_dataset (the student's region stays out of it) that counts its calls."""
    def get_bottleneck_dataset(model, img_dir, img_size):
        calls.append(img_dir)
        gen = utils.image_generator.flow_from_directory(
            img_dir, target_size=(img_size, img_size), classes=LABELS, batch_size=4,
            shuffle=False)
        batches = [next(gen) for _ in range(len(gen))]
        x = np.concatenate([model.predict_on_batch(images) for images, _ in batches])
        y = np.concatenate([labels for _, labels in batches])
        return tf.data.Dataset.from_tensor_slices((x, y)), gen.samples
    return get_bottleneck_dataset


def as_arrays(ds):
    pairs = list(ds.as_numpy_iterator())
    return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])


def test_bottleneck_cache_hits_and_notices_changed_images_and_weights(tmp_path, monkeypatch):
    from problem_2.p2_support import read_normalised, tiny_base

    retrain = load(2, "retrain")
    calls = []
    monkeypatch.setattr(retrain, "get_bottleneck_dataset", counting_extractor(calls))
    files = make_class_folders(tmp_path / "train", per_class=(2, 1, 2))
    base = tiny_base(filters=4)

    def run(model):
        return retrain.cached_bottleneck_dataset(model, str(tmp_path / "train"), 299,
                                                 cache_dir=str(tmp_path / "cache"))

    x1, _ = as_arrays(run(base)[0])
    ds2, n2 = run(base)
    assert len(calls) == 1, f"the second run must read the cache, it computed {len(calls)} times"
    x2, y2 = as_arrays(ds2)
    assert n2 == 5
    np.testing.assert_allclose(x2, x1, rtol=1e-6)
    np.testing.assert_array_equal(y2, np.eye(3)[[0, 0, 1, 2, 2]])
    paths = files["cat"] + files["dog"] + files["neg"]
    np.testing.assert_allclose(x2, base.predict_on_batch(np.stack([read_normalised(p)
                                                                   for p in paths])),
                               rtol=1e-4, atol=1e-5)

    write_image(files["dog"][0], smooth_image(299, 299, seed=99))  # same name, new content
    run(base)
    assert len(calls) == 2, "a changed image must be noticed"
    run(base)
    assert len(calls) == 2
    run(tiny_base(filters=4, seed=1))
    assert len(calls) == 3, "other weights must be noticed"
    run(base)
    assert len(calls) == 3, "the first weights' vectors stay cached"


def test_bottleneck_cache_keeps_out_what_does_not_match_the_folder(tmp_path, monkeypatch, capsys):
    from problem_2.p2_support import tiny_base

    retrain = load(2, "retrain")
    make_class_folders(tmp_path / "train", per_class=(1, 1, 1))
    wrong = tf.data.Dataset.from_tensor_slices((np.zeros((2, 4)), np.eye(3)[[0, 1]]))
    monkeypatch.setattr(retrain, "get_bottleneck_dataset", lambda model, img_dir, img_size:
                        (wrong, 2))
    for _ in range(2):
        ds, n = retrain.cached_bottleneck_dataset(tiny_base(filters=4), str(tmp_path / "train"),
                                                  299, cache_dir=str(tmp_path / "cache"))
        assert ds is wrong and n == 2, "what get_bottleneck_dataset returned is used as it is"
    assert "not cached" in capsys.readouterr().err
    assert not list((tmp_path / "cache").glob("*.npz"))


def test_retrain_reads_the_cache_before_training(tmp_path, monkeypatch):
    from problem_2.p2_support import tiny_base

    retrain = load(2, "retrain")
    calls = []
    monkeypatch.setattr(retrain, "get_bottleneck_dataset", counting_extractor(calls))
    base = tiny_base(filters=4)
    monkeypatch.setattr(retrain, "create_base_model", lambda weights=None: base)

    class Stop(Exception):
        pass

    def stop(*args, **kwargs):
        raise Stop

    monkeypatch.setattr(retrain, "fit_classifier", stop)
    monkeypatch.chdir(tmp_path)
    make_class_folders(tmp_path / "datasets" / "train", per_class=(1, 1, 1))
    for _ in range(2):
        with pytest.raises((Stop, NotImplementedError)):  # (ii) may be unfinished: no matter
            retrain.retrain("datasets/train", weights=None, steps=1)
    assert len(calls) == 1, f"the second retrain() must use the cache ({len(calls)} extractions)"
    assert len(list((tmp_path / "bottlenecks").glob("*.npz"))) == 1


# ---- TensorBoard: each batch's own loss and accuracy ------------------------------------------

def read_scalars(folder):
    values = {}
    for path in sorted(Path(folder).glob("events.out.tfevents.*")):
        for event in tf.compat.v1.train.summary_iterator(str(path)):
            for v in event.summary.value:
                value = tf.make_ndarray(v.tensor)
                if value.ndim == 0 and value.dtype.kind == "f":  # scalars (not Keras's text)
                    values.setdefault(v.tag, []).append((event.step, float(value)))
    return {tag: [x for _, x in sorted(pairs)] for tag, pairs in values.items()}


def test_tensorboard_gets_each_batch_s_own_loss_and_accuracy(tmp_path, monkeypatch):
    keras = pytest.importorskip("keras")
    retrain = load(2, "retrain")
    monkeypatch.setattr(retrain, "LOG_DIR", str(tmp_path))
    monkeypatch.setattr(retrain, "lr", 0.0)  # fixed weights: each batch's loss is known
    head = keras.Sequential([keras.Input((3,)), keras.layers.Dense(3, name="classifier"),
                             keras.layers.Softmax()])
    head.layers[0].set_weights([2 * np.eye(3, dtype=np.float32), np.zeros(3, np.float32)])
    x = np.tile(np.eye(3, dtype=np.float32)[0], (4, 1))  # every sample predicted "cat"
    right, wrong = np.eye(3, dtype=np.float32)[[0] * 4], np.eye(3, dtype=np.float32)[[1] * 4]
    order = [right, wrong, right, right, wrong, wrong]
    batches = tf.data.Dataset.from_tensor_slices((np.stack([x] * 6), np.stack(order)))
    retrain.fit_classifier(head, keras.losses.CategoricalCrossentropy(),
                           keras.metrics.CategoricalAccuracy(), batches, 6)

    p = np.exp([2.0, 0, 0]) / np.exp([2.0, 0, 0]).sum()
    loss = [-np.log(p[0]) if y is right else -np.log(p[1]) for y in order]
    accuracy = [1.0 if y is right else 0.0 for y in order]
    own = read_scalars(tmp_path / "train_per_batch")
    np.testing.assert_allclose(own["batch_loss"], loss, atol=1e-4)
    np.testing.assert_allclose(own["batch_categorical_accuracy"], accuracy, atol=1e-4)
    running = read_scalars(tmp_path / "train")  # Keras's: running means over the epoch
    np.testing.assert_allclose(running["batch_loss"], np.cumsum(loss) / np.arange(1, 7),
                               atol=1e-4)


def test_retrain_records_an_untrained_backbone_beside_the_model(tmp_path, monkeypatch):
    from problem_2.p2_support import tiny_base

    retrain = load(2, "retrain")
    base = tiny_base(filters=4)
    monkeypatch.setattr(retrain, "create_base_model", lambda weights=None: base)
    monkeypatch.setattr(retrain, "get_bottleneck_dataset", counting_extractor([]))
    monkeypatch.chdir(tmp_path)
    make_class_folders(tmp_path / "datasets" / "train", per_class=(1, 1, 1))
    model = str(tmp_path / "trained_models" / "trained.keras")
    for weights, untrained in [(None, True), ("imagenet", False)]:
        try:
            retrain.retrain("datasets/train", weights=weights, steps=2)
        except NotImplementedError as exc:
            pytest.skip(f"retrain() is not finished yet (parts ii and iii): {exc}")
        assert (utils.untrained_note(model) is not None) == untrained, (
            f"weights={weights}: trained.json must say untrained_backbone={untrained}")


def test_tensorflow_errors_are_shown_without_their_op_dump():
    errors = []
    for run in (lambda: tf.io.decode_image(b"not an image"),
                lambda: next(iter(tf.data.Dataset.from_tensors(b"not an image")
                                  .map(utils.decode_image_bytes)))):
        with pytest.raises(tf.errors.OpError) as e:
            run()
        errors.append(e.value)
    for exc in errors:
        text = utils.tf_error_text(exc)
        assert text and "\n" not in text and not any(s in text for s in ("{{", "[[", "[Op:")), (
            f"{exc.message!r} -> {text!r}")


def test_a_second_graph_in_one_process_holds_only_its_own_trace(tmp_path):
    """TF 2.21's trace_export leaves graph collection on; write_graph must not let later
    eager work (here: a training run) pile into the next trace."""
    keras = pytest.importorskip("keras")
    from tensorflow.core.protobuf import config_pb2

    from problem_2.p2_support import tiny_base

    retrain = load(2, "retrain")

    def traced_graphs(log_dir):
        counts = []
        for path in Path(log_dir, "graph").glob("events.out.tfevents.*"):
            for event in tf.compat.v1.train.summary_iterator(str(path)):
                for v in event.summary.value:
                    if v.tag == "full_model":
                        meta = config_pb2.RunMetadata()
                        meta.ParseFromString(tf.make_ndarray(v.tensor).item())
                        counts.append(len(meta.function_graphs))
        return counts

    model = keras.Sequential([tiny_base(filters=4), keras.layers.Dense(3, name="classifier")])
    model(np.zeros((1, 299, 299, 3), np.float32))
    retrain.write_graph(model, str(tmp_path / "first"))
    tf.data.Dataset.range(3).map(lambda i: i + 1).reduce(np.int64(0), lambda a, b: a + b)
    model.predict_on_batch(np.zeros((2, 299, 299, 3), np.float32))
    retrain.write_graph(model, str(tmp_path / "second"))
    first, second = traced_graphs(tmp_path / "first"), traced_graphs(tmp_path / "second")
    assert first == second == [1], f"function graphs per trace: first {first}, second {second}"


# ---- retrain.py: parts (ii) and (iii) checked first; the base model's summary -------------------

def with_retrain_regions(text, bodies):
    """retrain.py's text with the code of its regions replaced, in file order: get_bottleneck_dataset's
    (i), then retrain()'s (ii) and (iii); bodies[k] is None to keep region k. None where the
    file does not hold those three regions."""
    start, end = "######### Your code starts here #########", "######### Your code ends here #########"
    lines, out, k, inside = text.splitlines(), [], 0, False
    for line in lines:
        if line.strip() == start:
            inside, indent = True, line[: len(line) - len(line.lstrip())]
            out.append(line)
            if k < len(bodies) and bodies[k] is not None:
                out += [indent + ln for ln in bodies[k].strip("\n").splitlines()]
        elif line.strip() == end:
            inside, k = False, k + 1
            out.append(line)
        elif not inside or k >= len(bodies) or bodies[k] is None:
            out.append(line)
    return "\n".join(out) + "\n" if k == 3 else None


OWN_CLASSIFIER = '''
x0, y0 = next(iter(bottleneck_train_ds))
retrain_input = keras.Input(shape=(int(x0.shape[-1]),))
retrain_layer = keras.layers.Dense(int(y0.shape[-1]), name="classifier")
retrain_activation = keras.layers.Activation("softmax")
retrain_model = keras.Model(retrain_input, retrain_activation(retrain_layer(retrain_input)))
loss, metric = "categorical_crossentropy", "categorical_accuracy"
'''


@pytest.mark.timeout(300)
def test_a_mistake_in_the_full_model_stops_retrain_before_extraction_and_training(tmp_path):
    """A Keras 2 habit in part (iii), a keras.Input inside the Sequential, ends `python retrain.py
    --weights none` naming Problem 2 (iii) with the Keras 3 way, before any bottleneck vector is
    extracted and before any training step."""
    import shutil

    from kit import REPO_ROOT

    workdir = make_problem_dir(tmp_path, 2)
    (tmp_path / "tests").mkdir()
    shutil.copy2(REPO_ROOT / "tests" / "kitcore.py", tmp_path / "tests" / "kitcore.py")
    text = with_retrain_regions((workdir / "retrain.py").read_text(encoding="utf-8"), [None, OWN_CLASSIFIER, (
        "model = keras.Sequential([base_model, keras.Input(shape=(2048,)), retrain_layer, "
        "retrain_activation])\n")])
    if text is None or "parts_rehearsed" not in text:
        pytest.skip("retrain.py holds an earlier kit's given code (or lost a region's markers)")
    (workdir / "retrain.py").write_text(text, encoding="utf-8")
    make_class_folders(workdir / "datasets" / "train", per_class=(1, 1, 1), size=(40, 56))
    result = run_script(workdir, ["retrain.py", "--weights", "none", "--steps", "2"], timeout=240)
    assert result.returncode != 0, result.stdout[-2000:]
    assert "Problem 2 (iii)" in result.stderr and "Keras 3 way" in result.stderr, result.stderr[-2000:]
    assert "Traceback" not in result.stderr, result.stderr[-2000:]
    assert not (workdir / "bottlenecks").exists(), "bottleneck vectors were extracted before the check"
    assert "/step" not in result.stdout and "Generating Bottleneck" not in result.stdout, result.stdout[-2000:]


def test_base_model_summary_goes_to_a_file_and_a_short_form_is_printed(tmp_path, capsys):
    keras = pytest.importorskip("keras")
    inputs = keras.Input(shape=(4,))
    x = inputs
    for k in range(40):
        x = keras.layers.Dense(4, name=f"block{k}")(x)
    x = keras.layers.Dense(7, name="last_pooling")(x)
    model = keras.Model(inputs, x)
    utils.summarize_base_model(model, str(tmp_path / "logs"))
    printed = capsys.readouterr().out
    full = (tmp_path / "logs" / "base_model_summary.txt").read_text(encoding="utf-8")
    assert all(f"block{k} (Dense)" in full for k in range(40)) and "Total params" in full
    assert "last_pooling" in printed and "block39" in printed and "block0 " not in printed
    assert f"{model.count_params():,}" in printed and "base_model_summary.txt" in printed
    assert len(printed.splitlines()) < 25


# ---- the stand-in backbone (--weights stand-in) ----------------------------------------------

def test_stand_in_backbone_has_the_interface_the_scripts_rely_on(tmp_path, monkeypatch, capsys):
    """A 299 x 299 x 3 input, layers[-2] "mixed10" of 8 x 8 x 2048 (detect.py's regions), the
    2048-vector last; the same network every run; retrain.py passes the name through."""
    base = utils.create_base_model(utils.STAND_IN)
    assert "stand-in backbone" in capsys.readouterr().err
    assert tuple(base.input.shape) == (None, 299, 299, 3)
    assert tuple(base.output.shape) == (None, 2048)
    assert base.layers[-2].name == "mixed10" and tuple(base.layers[-2].output.shape) == (None, 8, 8, 2048)
    x = np.random.default_rng(0).uniform(-1, 1, (2, 299, 299, 3)).astype(np.float32)
    import keras
    conv = np.asarray(keras.Model(base.input, base.layers[-2].output)(x))
    np.testing.assert_allclose(np.asarray(base(x)), conv.mean(axis=(1, 2)), rtol=1e-4, atol=1e-5)
    again = utils.create_base_model(utils.STAND_IN)
    np.testing.assert_array_equal(np.asarray(again(x)), np.asarray(base(x)))

    make_class_folders(tmp_path / "train", per_class=(1, 1, 1), size=(40, 56))
    retrain = load(2, "retrain")
    seen = []
    monkeypatch.setattr(retrain, "retrain", lambda image_dir, weights, steps: seen.append(weights))
    monkeypatch.chdir(tmp_path)
    retrain.main(["--image_dir", "train", "--weights", "stand-in"])
    assert seen == [utils.STAND_IN], "--weights stand-in reaches create_base_model as its name, not a path"
