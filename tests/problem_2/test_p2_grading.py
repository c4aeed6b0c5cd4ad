"""Grading tests of Problem 2: retrain.py, classify.py, detect.py (grader-only).

Each part is graded on its own, with models the tests build from small stand-ins for
Inception-v3 (tests/problem_2/p2_support.py), never with the submission's retrain():
- a random tanh CNN (tiny_base) where any network will do;
- colour_base, whose features are mean colours, where an image with planted red / green
  patches must be found by the detector (red -> cat, green -> dog).
Every correct variant of SPEC.md passes: the softmax in the "classifier" Dense or after it,
the full model as Sequential([base, classifier, softmax]) or Sequential([base, retrain_model]),
probabilities or logits from the conv scheme, numpy arrays or tensors, a saliency map at the
network input's size or at the image's.
"""
import re

import numpy as np
import pytest

from kit import load
from problem_2.p2_support import (GREEN, GREY, IMG_SIZE, K, RED, as_log_scores, colour_base,
                                  is_probability, make_class_folders, noise_image,
                                  read_normalised, smooth_image, tiny_base,
                                  write_image)

tf = pytest.importorskip("tensorflow")
keras = pytest.importorskip("keras")


# ---- models as a submission's retrain() may build them -------------------------------------

LAYOUTS = ("Sequential([base, classifier, softmax])", "Sequential([base, retrain_model])",
           "Sequential([base, classifier with softmax activation])")


def full_model(base, kernel, bias, layout=LAYOUTS[0]):
    """The full model in one of SPEC.md's layouts, with classifier weights (kernel, bias)."""
    n_features, n_classes = kernel.shape
    if layout == LAYOUTS[0]:
        classifier = keras.layers.Dense(n_classes, name="classifier")
        model = keras.Sequential([base, classifier, keras.layers.Softmax()])
    elif layout == LAYOUTS[1]:
        features = keras.Input((n_features,))
        classifier = keras.layers.Dense(n_classes, name="classifier")
        head = keras.Model(features, keras.layers.Softmax()(classifier(features)))
        model = keras.Sequential([base, head])
    else:
        classifier = keras.layers.Dense(n_classes, activation="softmax", name="classifier")
        model = keras.Sequential([base, classifier])
    model(np.zeros((1, IMG_SIZE, IMG_SIZE, 3), np.float32))  # build
    classifier.set_weights([kernel, bias])
    return model


def random_head(n_features, seed=0, scale=1.0):
    rng = np.random.default_rng(seed)
    return (rng.normal(0, scale, (n_features, 3)).astype(np.float32),
            rng.normal(0, 0.1, 3).astype(np.float32))


def colour_head(gain=20.0):
    """Classifier on mean colours: red -> cat, green -> dog, blue -> neg."""
    return gain * np.eye(3, dtype=np.float32), np.zeros(3, np.float32)


def on_some_layout(part, check, base, kernel, bias, layouts=LAYOUTS):
    """Pass when check(model) passes for one of SPEC.md's model layouts: a submission's
    detect.py is written for the layout its own retrain() builds."""
    errors = []
    for layout in layouts:
        try:
            check(full_model(base, kernel, bias, layout))
            return
        except NotImplementedError:
            raise
        except Exception as exc:  # an assertion, or an error in the code under test
            errors.append(f"  {layout}: {type(exc).__name__}: {exc}")
    pytest.fail(f"{part}: wrong for every model layout of SPEC.md:\n" + "\n".join(errors),
                pytrace=False)


def softmax(z):
    e = np.exp(z - z.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


# ---- (i) get_bottleneck_dataset ------------------------------------------------------------

@pytest.mark.part("2.i", points=3)
def test_bottleneck_vectors_are_base_outputs_in_label_order(tmp_path, monkeypatch):
    retrain = load(2, "retrain")
    files = make_class_folders(tmp_path / "train", per_class=(2, 3, 2))
    write_image(tmp_path / "train" / "other" / "ignored.jpg", smooth_image(IMG_SIZE, IMG_SIZE))
    # Several batches, the last one partial, as with the real 450 images.
    monkeypatch.setattr(retrain, "BOTTLENECK_BATCH_SIZE", 3, raising=False)
    base = tiny_base(filters=5)

    ds, n = retrain.get_bottleneck_dataset(base, str(tmp_path / "train"), IMG_SIZE)

    assert int(n) == 7, f"7 images in the folder, got count {n}"
    pairs = list(ds.as_numpy_iterator())
    assert len(pairs) == 7, f"the data set must hold one element per image, got {len(pairs)}"
    x = np.stack([np.reshape(p[0], -1) for p in pairs])
    y = np.stack([np.reshape(p[1], -1) for p in pairs])
    paths = files["cat"] + files["dog"] + files["neg"]
    expected_x = base.predict_on_batch(np.stack([read_normalised(p) for p in paths]))
    expected_y = np.eye(3)[[0, 0, 1, 1, 1, 2, 2]]
    assert x.shape == (7, 5), f"bottleneck vectors of size 5 expected, got {x.shape[1:]}"
    np.testing.assert_allclose(y, expected_y, err_msg="labels: one-hot, in the order of LABELS")
    np.testing.assert_allclose(x, expected_x, rtol=1e-3, atol=1e-4, err_msg=(
        "bottleneck vectors must be the base model's outputs on the normalised images, "
        "in the generator's order"))


# ---- (ii), (iii) retrain ---------------------------------------------------------------------

class _StopAfterFit(Exception):
    pass


def separable_bottlenecks(n_per_class=30, dim=6, seed=0):
    rng = np.random.default_rng(seed)
    centres = 4.0 * np.eye(3, dim)
    x = np.concatenate([c + rng.normal(0, 0.5, (n_per_class, dim)) for c in centres])
    y = np.repeat(np.eye(3), n_per_class, axis=0)
    return x.astype(np.float32), y.astype(np.float32)


def run_retrain(monkeypatch, tmp_path, steps, stop_after_fit, train=True):
    """Run the submission's retrain() on a synthetic, separable bottleneck set (dim 6) with a
    tiny base network; returns what fit_classifier got, the base and the data."""
    retrain = load(2, "retrain")
    x, y = separable_bottlenecks()
    base = tiny_base(filters=x.shape[1])
    seen = {}
    real_fit = retrain.fit_classifier

    def fake_fit(retrain_model, loss, metric, train_batches, steps):
        seen.update(retrain_model=retrain_model, loss=loss, metric=metric)
        if train:
            real_fit(retrain_model, loss, metric, train_batches, steps)
        if stop_after_fit:
            raise _StopAfterFit

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(retrain, "create_base_model", lambda weights=None: base)
    monkeypatch.setattr(retrain, "get_bottleneck_dataset",
                        lambda model, img_dir, img_size: (
                            tf.data.Dataset.from_tensor_slices((x, y)), len(x)))
    monkeypatch.setattr(retrain, "fit_classifier", fake_fit)
    try:
        retrain.retrain("datasets/train", weights=None, steps=steps)
    except _StopAfterFit:
        pass
    return seen, base, x, y


def find_classifier(model):
    for layer in model.layers:
        if layer.name == "classifier":
            return layer
        if isinstance(layer, keras.Model):
            found = find_classifier(layer)
            if found is not None:
                return found
    return None


def check_head_output(retrain_model, x):
    """The classifier's output: softmax(x W + b) (softmax after or inside the Dense) or the
    logits x W + b themselves (a model trained with from_logits=True)."""
    classifier = find_classifier(retrain_model)
    assert classifier is not None, 'the linear classifier must be a layer named "classifier"'
    kernel, bias = [np.asarray(w, np.float64) for w in classifier.get_weights()]
    logits = x.astype(np.float64) @ kernel + bias
    out = np.asarray(retrain_model(x), np.float64)
    assert out.shape == (len(x), 3), f"one score per label expected, got shape {out.shape}"
    ok = np.allclose(out, softmax(logits), atol=1e-5) or np.allclose(out, logits, atol=1e-4)
    assert ok, "the model's output must be softmax(classifier(x)) (or its logits)"
    return out


@pytest.mark.part("2.ii", points=2)
def test_classifier_is_one_dense_layer_on_the_bottleneck(monkeypatch, tmp_path):
    seen, _, x, _ = run_retrain(monkeypatch, tmp_path, steps=1, stop_after_fit=True, train=False)
    model = seen["retrain_model"]
    classifier = find_classifier(model)
    assert classifier is not None, 'the linear classifier must be a layer named "classifier"'
    assert isinstance(classifier, keras.layers.Dense), "the classifier is a Dense layer"
    assert classifier.count_params() == 6 * 3 + 3, (
        f"a linear classifier on 6-vectors for 3 labels has 6*3+3 parameters, "
        f"got {classifier.count_params()}")
    assert model.count_params() == 6 * 3 + 3, "only the classifier's weights are trained"
    check_head_output(model, x)


@pytest.mark.part("2.ii", points=3)
def test_training_separates_a_separable_bottleneck_set(monkeypatch, tmp_path):
    seen, _, x, y = run_retrain(monkeypatch, tmp_path, steps=300, stop_after_fit=True)
    out = check_head_output(seen["retrain_model"], x)
    accuracy = np.mean(np.argmax(out, 1) == np.argmax(y, 1))
    assert accuracy >= 0.95, (
        f"after 300 SGD steps on a linearly separable set, training accuracy is only "
        f"{accuracy:.0%}: check the loss (it must match the model's output: probabilities, "
        "or from_logits=True for logits) and the labels")
    # The loss must be a cross-entropy-like loss that goes down, and the metric an accuracy.
    loss = seen["loss"]
    loss_fn = keras.losses.get(loss) if isinstance(loss, str) else loss
    assert float(np.mean(loss_fn(y, out))) < float(np.mean(loss_fn(y, np.full_like(out, 1 / 3)))), \
        "the trained model must have a lower loss than a uniform guess"


@pytest.mark.part("2.iii", points=3)
def test_full_model_is_the_classifier_on_the_base(monkeypatch, tmp_path):
    try:
        seen, base, _, _ = run_retrain(monkeypatch, tmp_path, steps=1, stop_after_fit=False,
                                       train=False)
        earlier_part_unfinished = False
    except NotImplementedError as exc:
        if "(iii)" in str(exc):
            raise
        earlier_part_unfinished = True
    if earlier_part_unfinished:  # (outside the except: the report shows only this message)
        pytest.fail("Problem 2 (iii) could not be checked: retrain() raises "
                    "NotImplementedError before the full model (an earlier part is unfinished)",
                    pytrace=False)
    path = tmp_path / "trained_models" / "trained.keras"
    assert path.is_file(), "retrain() must save the full model (given code after the part)"
    model = keras.models.load_model(path)
    images = np.random.default_rng(3).uniform(-1, 1, (4, IMG_SIZE, IMG_SIZE, 3)).astype(np.float32)
    expected = np.asarray(seen["retrain_model"](base(images)))
    got = np.asarray(model(images))
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-5, err_msg=(
        "the full model must give the classifier's output on the base model's features"))
    assert model.layers[0].name == base.name, (
        "the base model must come first in the full model (detect.py uses model.layers[0])")


# ---- (vi) classify ---------------------------------------------------------------------------

def colour_folder(root):
    """Images whose mean colour decides the colour model's class; returns the misclassified."""
    plan = {"cat": [RED, RED, GREEN, RED], "dog": [GREEN, (0, 0, 255), GREEN],
            "neg": [(0, 0, 255), (0, 0, 255)]}
    wrong = set()
    predicted = {RED: "cat", GREEN: "dog", (0, 0, 255): "neg"}
    for label, colours in plan.items():
        for k, colour in enumerate(colours):
            name = f"{label}_{k:02d}.jpg"
            write_image(root / label / name, noise_image(72, 96, seed=k, base=colour, spread=10))
            if predicted[colour] != label:
                wrong.add(name)
    return wrong, sum(map(len, plan.values()))


def colour_classifier():
    model = keras.Sequential([keras.Input((IMG_SIZE, IMG_SIZE, 3)),
                              keras.layers.GlobalAveragePooling2D(),
                              keras.layers.Dense(3), keras.layers.Softmax()])
    model.layers[1].set_weights(list(colour_head()))
    return model


def run_classify(tmp_path, capsys):
    classify = load(2, "classify")
    wrong, n = colour_folder(tmp_path / "test")
    capsys.readouterr()
    result = classify.classify(colour_classifier(), str(tmp_path / "test"))
    out = capsys.readouterr().out
    return out, wrong, n, result


@pytest.mark.part("2.vi", points=2)
def test_classify_prints_count_and_accuracy(tmp_path, capsys):
    out, wrong, n, _ = run_classify(tmp_path, capsys)
    m = re.search(r"Evaluated on (\d+) samples", out)
    assert m and int(m.group(1)) == n, f"expected 'Evaluated on {n} samples.' in:\n{out}"
    m = re.search(r"Accuracy: ([0-9.]+)\s*%", out)
    assert m, f"expected 'Accuracy: X%' in:\n{out}"
    expected = 100.0 * (n - len(wrong)) / n
    assert abs(float(m.group(1)) - expected) <= 0.51, \
        f"accuracy should be {expected:.1f}%, printed {m.group(1)}%"


@pytest.mark.part("2.vi", points=2)
def test_classify_prints_exactly_the_misclassified_files(tmp_path, capsys):
    out, wrong, _, _ = run_classify(tmp_path, capsys)
    printed = set(re.findall(r"(?:cat|dog|neg)_\d\d\.jpg", out))
    assert printed == wrong, (f"misclassified images: {sorted(wrong)}; printed: "
                              f"{sorted(printed)}")


# ---- (vii) brute force -----------------------------------------------------------------------

@pytest.mark.part("2.vii", points=1)
def test_brute_force_shape_and_probabilities(tmp_path):
    detect = load(2, "detect")
    path = write_image(tmp_path / "img.jpg", smooth_image(120, 200, seed=4))
    model = full_model(tiny_base(), *random_head(6, scale=3.0))
    for nH, nW in [(3, 5), (8, 8)]:
        out = np.asarray(detect.compute_brute_force_classification(model, str(path), nH, nW))
        assert out.shape == (nH, nW, 3), f"expected shape ({nH}, {nW}, 3), got {out.shape}"
        assert is_probability(out), "each window's entry must be class probabilities"


def planted_image(height, width, cells, grid, margin=False):
    """A grey image with patches of colour filling some cells of a grid of windows (less
    1/8 of a cell on each side with margin)."""
    img = np.full((height, width, 3), GREY, np.uint8)
    ch, cw = height // grid[0], width // grid[1]
    mh, mw = (ch // 8, cw // 8) if margin else (0, 0)
    for (i, j), colour in cells.items():
        img[i * ch + mh: (i + 1) * ch - mh, j * cw + mw: (j + 1) * cw - mw] = colour
    return img


@pytest.mark.part("2.vii", points=3)
def test_brute_force_finds_the_window_holding_a_pattern(tmp_path):
    detect = load(2, "detect")
    # Patterns two windows away from the border: with any padding up to a whole window, no
    # window around them is clipped by the border (a clipped window would see more of them).
    grid = (6, 8)
    cells = {(2, 5): RED, (3, 2): GREEN}
    path = write_image(tmp_path / "planted.jpg", planted_image(240, 320, cells, grid), quality=100)
    model = full_model(colour_base(), *colour_head())
    out = np.asarray(detect.compute_brute_force_classification(model, str(path), *grid))
    assert out.shape == (6, 8, 3), f"expected shape (6, 8, 3), got {out.shape}"
    for (i, j), k in [((2, 5), 0), ((3, 2), 1)]:
        scores = out[:, :, k]
        label = ["cat", "dog"][k]
        top = tuple(int(v) for v in np.unravel_index(scores.argmax(), scores.shape))
        # Padded by a whole window, a neighbour sees as much of the pattern: a tie is fine.
        assert scores[i, j] >= scores.max() - 0.02, (
            f"the {label} pattern fills window (row {i}, column {j}), but the highest "
            f"{label} probability is at {top}:\n{np.round(scores, 2)}")
        # Windows two or more cells away never overlap the pattern (padding <= one window).
        far = [scores[a, b] for a in range(6) for b in range(8) if max(abs(a - i), abs(b - j)) >= 2]
        assert max(far) < scores[i, j] - 0.2, (
            f"windows far from the {label} pattern score as high as the one holding it:\n"
            f"{np.round(scores, 2)}")


# ---- (x) convolutional KxK -----------------------------------------------------------------

def check_linearity(detect, model, base, kernel, bias, path):
    out = np.asarray(detect.compute_convolutional_KxK_classification(model, str(path)))
    assert out.shape == (K, K, 3), f"expected shape ({K}, {K}, 3), got {out.shape}"
    scores = as_log_scores(out).reshape(K * K, 3)
    pooled = np.asarray(base.predict_on_batch(read_normalised(path)[None]), np.float64)
    pooled_logits = pooled[0] @ kernel + bias
    # Global average pooling is linear: the mean of the K*K regions' logits is the logits
    # of the whole image (up to a constant across classes for log-probabilities).
    d = scores.mean(axis=0) - pooled_logits
    assert np.allclose(d - d.mean(), 0.0, atol=2e-3 * max(1.0, np.abs(pooled_logits).max())), (
        "the mean over the K*K regions of the classifier's logits must equal the logits of "
        f"the whole (pooled) image; differences {d - d.mean()}")


@pytest.mark.part("2.x", points=2)
def test_conv_regions_average_to_the_whole_image(tmp_path):
    detect = load(2, "detect")
    path = write_image(tmp_path / "img.jpg", smooth_image(200, 260, seed=6))
    base = tiny_base()
    kernel, bias = random_head(6, scale=3.0)
    on_some_layout("Problem 2 (x)", lambda m: check_linearity(detect, m, base, kernel, bias, path),
                   base, kernel, bias)


@pytest.mark.part("2.x", points=3)
def test_conv_region_holding_a_pattern_scores_highest(tmp_path):
    detect = load(2, "detect")
    cells = {(1, 6): RED, (6, 2): GREEN}
    # 296 = 8 cells of 37 pixels: the image's cells are the last convolution's regions.
    path = write_image(tmp_path / "planted.jpg", planted_image(296, 296, cells, (8, 8), margin=True))
    base = colour_base()
    kernel, bias = colour_head()

    def check(model):
        out = np.asarray(detect.compute_convolutional_KxK_classification(model, str(path)))
        assert out.shape == (K, K, 3), f"expected shape ({K}, {K}, 3), got {out.shape}"
        for (i, j), k in [((1, 6), 0), ((6, 2), 1)]:
            scores = out[:, :, k]
            top = np.unravel_index(scores.argmax(), scores.shape)
            assert top == (i, j), (f"the {['cat', 'dog'][k]} pattern is in region ({i}, {j}) "
                                   f"(row, column), the highest score is at {top}")

    on_some_layout("Problem 2 (x)", check, base, kernel, bias)


# ---- (xii) saliency ------------------------------------------------------------------------

def run_saliency(detect, model, path, tmp_path, monkeypatch):
    workdir = tmp_path / "Problem_2"
    workdir.mkdir(exist_ok=True)
    monkeypatch.chdir(workdir)  # the plot goes to ../plots/saliency.png
    M, top_class = detect.compute_and_plot_saliency(model, str(path))
    assert (tmp_path / "plots" / "saliency.png").is_file(), "no plot at ../plots/saliency.png"
    return np.asarray(M, np.float64), int(np.asarray(top_class))


def fd_saliency(score, x, pixels, eps):
    """Finite-difference M_ij = max_c |d score / d x_ijc| at the given (i, j) pixels of x."""
    batch = []
    for i, j in pixels:
        for c in range(3):
            for sign in (1, -1):
                xp = x.copy()
                xp[i, j, c] += sign * eps
                batch.append(xp)
    s = np.asarray(score(np.stack(batch)), np.float64).reshape(len(pixels), 3, 2)
    grad = (s[..., 0] - s[..., 1]) / (2 * eps)
    return np.abs(grad).max(axis=1)


def check_saliency(detect, model, base, kernel, bias, path, raw, tmp_path, monkeypatch):
    M, top_class = run_saliency(detect, model, path, tmp_path, monkeypatch)
    h, w = raw.shape[:2]
    assert M.ndim == 2 and M.shape in {(h, w), (IMG_SIZE, IMG_SIZE)}, (
        f"M must be a 2-D map of the image's size {(h, w)} or the network input's "
        f"{(IMG_SIZE, IMG_SIZE)}, got shape {M.shape}")
    assert np.all(M >= 0), "M_ij = max_c |w_ijc| is never negative"
    logits = np.asarray(base.predict_on_batch(read_normalised(path)[None]))[0] @ kernel + bias
    assert top_class == int(np.argmax(logits)), (
        f"the top class is {int(np.argmax(logits))} (argmax of the scores), got {top_class}")

    def score_from_input(x):  # pre-softmax score of the top class, from network inputs
        return (np.asarray(base.predict_on_batch(x.astype(np.float32)), np.float64)
                @ kernel + bias)[:, top_class]

    rng = np.random.default_rng(7)
    if M.shape == (h, w):  # gradient with respect to the image's own pixels
        pixels = [(int(a), int(b)) for a, b in zip(rng.integers(0, h, 24), rng.integers(0, w, 24))]

        def score(images):
            x = tf.image.resize(images / 127.5 - 1.0, (IMG_SIZE, IMG_SIZE)).numpy()
            return score_from_input(x)

        ref = fd_saliency(score, raw.astype(np.float64), pixels, eps=4.0)
    else:  # gradient with respect to the network input
        pixels = [(int(a), int(b)) for a, b in rng.integers(0, IMG_SIZE, (24, 2))]
        ref = fd_saliency(score_from_input, read_normalised(path).astype(np.float64), pixels,
                          eps=0.03)
    got = np.array([M[i, j] for i, j in pixels])
    # Any positive scale (gradients of raw or normalised pixels) shows the same map.
    s = float(got @ ref) / float(ref @ ref)
    assert s > 0 and np.linalg.norm(got - s * ref) <= 0.05 * np.linalg.norm(s * ref), (
        "M does not match a finite-difference estimate of max_c |d score / d pixel| for the "
        "top class's pre-softmax score:\n"
        f"  M at sampled pixels: {np.round(got / max(np.abs(got).max(), 1e-30), 3)}\n"
        f"  finite differences:  {np.round(ref / max(ref.max(), 1e-30), 3)}")


@pytest.mark.part("2.xii", points=1)
def test_saliency_map_shape_sign_and_top_class(tmp_path, monkeypatch):
    detect = load(2, "detect")
    raw = smooth_image(48, 64, seed=8)
    path = write_image(tmp_path / "img.jpg", raw)
    base = tiny_base()
    kernel, bias = random_head(6, seed=1, scale=3.0)
    model = full_model(base, kernel, bias)
    M, top_class = run_saliency(detect, model, path, tmp_path, monkeypatch)
    assert M.ndim == 2 and M.shape in {(48, 64), (IMG_SIZE, IMG_SIZE)}, f"M has shape {M.shape}"
    assert np.all(M >= 0) and M.max() > 0, "M_ij = max_c |w_ijc| is >= 0 and not all zero"
    logits = np.asarray(base.predict_on_batch(read_normalised(path)[None]))[0] @ kernel + bias
    assert top_class == int(np.argmax(logits)), "the top class is the argmax of the scores"


@pytest.mark.part("2.xii", points=3)
def test_saliency_matches_finite_differences_of_the_top_score(tmp_path, monkeypatch):
    detect = load(2, "detect")
    path = tmp_path / "img.jpg"
    write_image(path, smooth_image(48, 64, seed=9), quality=100)
    raw = np.asarray(tf.io.decode_jpeg(tf.io.read_file(str(path)), channels=3))
    base = tiny_base(seed=2)
    kernel, bias = random_head(6, seed=2, scale=3.0)
    on_some_layout("Problem 2 (xii)",
                   lambda m: check_saliency(detect, m, base, kernel, bias, path, raw, tmp_path,
                                            monkeypatch),
                   base, kernel, bias)
