"""Grading tests of Problem 2: retrain.py, classify.py, detect.py (grader-only).

Each part is graded on its own: the submission's code runs only in the worker process of the
test's part (kit.worker), which holds the file with the submission's region(s) of part k and
the reference's other regions. The probes (tests/problem_2/probes_p2_grading.py) build every
model there from small stand-ins for Inception-v3 (tests/problem_2/p2_support.py) with
Inception-v3's sizes (2048-vectors, 8 x 8 regions), never with the submission's retrain()
(one 2.iii test checks the submission's own (ii) and (iii) together, see there), and return
raw values; this file builds the same stand-ins, computes every expected value and decides:
- a random tanh CNN (tiny_base) where any network will do;
- colour_base, whose features are mean colours, where an image with planted red / green
  patches must be found by the detector (red -> cat, green -> dog).
Every correct variant passes: the softmax in the "classifier" Dense or after it, or
a logits model trained with a from_logits loss; the full model as
Sequential([base, classifier, softmax]) or Sequential([base, retrain_model]); probabilities or
logits from the conv scheme; numpy arrays or tensors; a saliency map at the network input's
size or at the image's. The bars are in bars_p2.py; the spread the sweep measured against
them is in docs/thresholds.md.
"""
import re

import numpy as np
import pytest

from grader import feedback, kit
from grader.kit import explain
from problem_2 import bars_p2
from problem_2 import probes_p2_grading as probes
from problem_2.p2_support import (BOTTLENECK, GREEN, IMG_SIZE, K, RED, colour_head, far_score,
                                  is_probability, labelled_batch, make_class_folders, noise_image,
                                  output_kind, planted_image, pooled_scores, random_head,
                                  read_normalised, region_offsets, saliency_rel_error,
                                  same_stand_in, separable_bottlenecks, smooth_image, softmax,
                                  tiny_base, windows_differ, write_image)

tf = pytest.importorskip("tensorflow")
keras = pytest.importorskip("keras")

LABELS = ("cat", "dog", "neg")


# ---- models as a submission's retrain() may build them -------------------------------------

LAYOUTS = probes.LAYOUTS  # the layouts of the full model students write (built in the worker)
full_model = probes.full_model  # (dev/sweep/sweep_p2.py builds them in its own process)


def on_some_layout(check, layouts=LAYOUTS):
    """Pass when check(layout) passes for one of the model layouts students write (check(k) runs the
    submission in the worker on the full model of layout k): a submission's detect.py is
    written for the layout its own retrain() builds."""
    errors = []
    for k, layout in enumerate(layouts):
        try:
            check(k)
            return
        except (NotImplementedError, kit.WorkerFailed):
            raise
        except Exception as exc:  # an assertion, or an error in the code under test
            errors.append((layout, exc))
    first = errors[0][1]
    if not isinstance(first, AssertionError) and all(
            type(e) is type(first) and str(e) == str(first) for _, e in errors):
        raise first  # the same error on every layout: report it as raised (hint, your lines)
    pytest.fail("wrong for every model layout of the handout:\n" + "\n".join(
        f"  with the full model {layout}: {type(e).__name__}: {feedback.what_it_did(e)}"
        for layout, e in errors),
        pytrace=False)


# ---- (i) get_bottleneck_dataset ------------------------------------------------------------

@pytest.mark.part("2.i", points=3)
def test_bottleneck_vectors_are_base_outputs_in_label_order():
    w = kit.worker("2.i")
    with explain("Problem 2 (i): get_bottleneck_dataset must return a data set of "
                 "(bottleneck vector, one-hot label) pairs, one per image, in the generator's "
                 "order: the base model's output on each normalised image with that image's "
                 "label."):
        train = w.new_dir("train")
        files = make_class_folders(train, per_class=(2, 3, 2))
        write_image(train / "other" / "ignored.jpg", smooth_image(IMG_SIZE, IMG_SIZE))
        # Several batches (3 images each), the last one partial, as with the real 450 images.
        got = w.call(probes.bottleneck_pairs, train, batch_size=3)
        base = tiny_base()
        same_stand_in(got["base_sum"], base)

        n = got["n"]
        assert int(n) == 7, f"7 images in the folder, got the count {n}"
        pairs = got["pairs"]
        assert len(pairs) == 7, f"the data set must hold one element per image (7), got {len(pairs)}"
        x = np.stack([np.reshape(p[0], -1) for p in pairs])
        y = np.stack([np.reshape(p[1], -1) for p in pairs])
        paths = files["cat"] + files["dog"] + files["neg"]
        expected_x = base.predict_on_batch(np.stack([read_normalised(p) for p in paths]))
        expected_y = np.eye(3)[[0, 0, 1, 1, 1, 2, 2]]
        assert x.shape == (7, BOTTLENECK), (
            f"bottleneck vectors of the base model's size {BOTTLENECK} expected, got {x.shape[1:]}")
        assert y.shape == (7, 3) and np.allclose(y, expected_y), (
            f"labels must be one-hot in the order of the images (cat, cat, dog, dog, dog, neg, "
            f"neg): expected classes {expected_y.argmax(1).tolist()}, got "
            f"{np.asarray(y).reshape(7, -1).argmax(1).tolist()}")
        err = np.abs(x - expected_x).max(axis=1)
        bad = [i for i, e in enumerate(err)
               if e > bars_p2.BOTTLENECK_ATOL + bars_p2.BOTTLENECK_RTOL * np.abs(expected_x[i]).max()]
        assert not bad, (
            f"the bottleneck vectors of images {bad} (of 0-6, in the generator's order) are not "
            f"the base model's outputs on those normalised images (largest difference "
            f"{err.max():.3g}): each vector must belong to the image its label belongs to")


# ---- (ii), (iii) retrain ---------------------------------------------------------------------

def retrain_folder(w, name="retrain"):
    """A fresh folder of the worker where retrain() runs (it writes trained_models/ there)."""
    return w.new_dir(name, writable=True)


def head_output_kind(facts, x):
    """'probabilities' if the model outputs softmax(x W + b) of its "classifier" (the softmax
    after or inside the Dense), 'logits' if it outputs x W + b; fails otherwise. facts: what
    probes.head_facts returned for the model on x."""
    assert facts["found"], 'no layer named "classifier" in the model'
    kernel, bias = [np.asarray(w, np.float64) for w in facts["weights"]]
    logits = x.astype(np.float64) @ kernel + bias
    out = np.asarray(facts["out"], np.float64)
    assert out.shape == (len(x), 3), f"one output per label expected, shape {(len(x), 3)}; got {out.shape}"
    kind = output_kind(out, logits)
    if kind:
        return kind, out
    pytest.fail("the model's output is neither softmax(classifier(x)) (a probability vector "
                f"over the 3 classes) nor the classifier's scores: for the first vector it gave "
                f"{np.round(out[0], 4).tolist()}, softmax of the scores is "
                f"{np.round(softmax(logits[:1])[0], 4).tolist()}", pytrace=False)


SENTENCE_II = ("Problem 2 (ii): the linear classifier must be one Dense layer named "
               "\"classifier\" on the bottleneck vectors (2048 for Inception-v3) with one output "
               "per label, followed by the activation that turns its scores into a probability "
               "vector over the classes, with a loss and a metric that fit that output.")


@pytest.mark.part("2.ii", points=1)
def test_classifier_is_one_dense_layer_on_the_bottleneck():
    w = kit.worker("2.ii")
    with explain(SENTENCE_II):
        x, y = separable_bottlenecks()
        facts = w.call(probes.retrained_head, retrain_folder(w), x, y, steps=1, train=False)
        assert facts["found"], 'no layer named "classifier" in the model'
        assert facts["is_dense"], (
            f'the "classifier" layer must be a Dense layer, got {facts["type"]}')
        n = BOTTLENECK * 3 + 3
        assert facts["params"] == n, (
            f"a linear classifier on {BOTTLENECK}-vectors for 3 labels has {BOTTLENECK}*3+3 = "
            f"{n} parameters, got {facts['params']}")
        assert facts["model_params"] == n, (
            f"the model must train only the classifier's {n} parameters, it has "
            f"{facts['model_params']}")
        assert facts["trainable_params"] == n, (
            f"the classifier's {n} parameters must be trainable (the model trains them); "
            f"{facts['trainable_params']} are")
        head_output_kind(facts, x)


@pytest.mark.part("2.ii", points=2)
def test_loss_and_metric_fit_the_classifier_output():
    w = kit.worker("2.ii")
    with explain(SENTENCE_II):
        # Classifier scores chosen by the test: kernel 2 * identity on the first 3 features.
        scores, classes, x = labelled_batch(np.random.default_rng(5))
        y = np.eye(3, dtype=np.float32)[classes]
        facts = w.call(probes.loss_and_metric, retrain_folder(w), *separable_bottlenecks(),
                       2.0 * np.eye(BOTTLENECK, 3, dtype=np.float32), x, y)
        assert facts["found"], 'no layer named "classifier" in the model'
        kind, out = head_output_kind(facts, x)
        p = softmax(scores)
        cross_entropy = float(np.mean(-np.log(p[np.arange(len(y)), classes])))
        accuracy = float(np.mean(p.argmax(1) == classes))  # 0.5 by construction
        # The loss on the model's output as plain numbers (the probe applies it to the output
        # it returned): Keras's compiled model quietly takes the logits behind a Softmax
        # layer, which would hide a loss that contradicts it.
        loss = float(np.mean(np.asarray(facts["loss"], np.float64)))
        assert abs(loss - cross_entropy) <= bars_p2.LOSS_REL_TOL * max(1.0, cross_entropy), (
            f"on a batch where the model outputs {kind}, the loss gives {loss:.4f}, but the "
            f"cross-entropy of the class probabilities the model outputs is {cross_entropy:.4f}: "
            "the loss does not fit the model's output (e.g. a loss told the output is logits "
            "when it is probabilities, or the reverse, or a binary loss on 3 exclusive classes)")
        # The metric as the given fit_classifier compiles it (a string is resolved there).
        result = w.call(probes.evaluate_metric, x, y)
        metrics = {k: float(v) for k, v in result.items() if k != "loss"}
        assert len(metrics) == 1, f"one evaluation metric expected, got {sorted(metrics)}"
        (name, value), = metrics.items()
        assert abs(value - accuracy) <= bars_p2.METRIC_TOL, (
            f"on a batch where the model picks the right class for {accuracy:.0%} of the "
            f"vectors, the metric {name!r} gave {value:.4f}: the metric must be the accuracy "
            "over the 3 exclusive classes (argmax of the output vs the one-hot label)")


@pytest.mark.part("2.ii", points=2)
def test_training_separates_a_separable_bottleneck_set():
    w = kit.worker("2.ii")
    with explain(SENTENCE_II):
        x, y = separable_bottlenecks()
        steps = bars_p2.TRAIN_STEPS
        facts = w.call(probes.retrained_head, retrain_folder(w), x, y, steps=steps, train=True)
        _, out = head_output_kind(facts, x)
        accuracy = float(np.mean(np.argmax(out, 1) == np.argmax(y, 1)))
        assert accuracy >= bars_p2.TRAIN_ACCURACY_BAR, (
            f"after {steps} SGD steps (the given training code) on a linearly separable "
            f"set of 90 bottleneck vectors, the training accuracy is {accuracy:.0%}; the bar is "
            f"{bars_p2.TRAIN_ACCURACY_BAR:.0%}")


@pytest.mark.part("2.iii", points=2)
def test_full_model_is_the_trained_classifier_on_the_base():
    w = kit.worker("2.iii")
    with explain("Problem 2 (iii): the full model must be a Sequential model of the base model "
                 "(first) and the newly trained classifier, from an image to the classifier's "
                 "output; retrain() saves it (given code)."):
        folder = retrain_folder(w)
        facts = w.call(probes.saved_full_model, folder, *separable_bottlenecks())
        base = tiny_base()
        same_stand_in(facts["base_sum"], base)
        model = saved_full_model(folder)
        assert model.layers[0].name == base.name, (
            f"the base model must come first in the full model (detect.py uses "
            f"model.layers[0]); model.layers[0] is {model.layers[0].name!r}")
        images = np.random.default_rng(3).uniform(-1, 1, (4, IMG_SIZE, IMG_SIZE, 3)).astype(np.float32)
        features = np.asarray(base(images), np.float64)
        assert facts["weights"] is not None, 'no layer named "classifier" in the trained model'
        kernel, bias = [np.asarray(v, np.float64) for v in facts["weights"]]
        logits = features @ kernel + bias
        got = np.asarray(model(images), np.float64)
        assert got.shape == (4, 3), f"one output per label expected, shape (4, 3); got {got.shape}"
        assert output_kind(got, logits), (
            "the full model's output is not the trained classifier's output on the base "
            f"model's features: for the first image it gave {np.round(got[0], 4).tolist()}, "
            f"the trained classifier gives {np.round(softmax(logits[:1])[0], 4).tolist()}")
        labels = np.eye(3, dtype=np.float32)[[0, 1, 2, 0]]
        model.evaluate(images, labels, verbose=0)  # saved compiled: classify may evaluate


@pytest.mark.part("2.iii", points=1)
def test_full_model_ends_as_the_submissions_own_classifier():
    """The submission's own (ii) and (iii) together (its whole retrain.py, in the worker):
    the full model must give what its own classifier gives (probabilities for a softmax
    classifier, logits for a logits one)."""
    w = kit.worker("2.iii")
    with explain("Problem 2 (iii): the full model must end with the same output as your "
                 "linear classifier of part (ii) (its activation included), on the base "
                 "model's features."):
        images = np.random.default_rng(4).uniform(-1, 1, (3, IMG_SIZE, IMG_SIZE, 3)).astype(np.float32)
        folder = retrain_folder(w, "own")
        try:
            facts = w.call(probes.saved_full_model, folder, *separable_bottlenecks(), whole=True,
                           images=images)
        except kit.SubmissionRaised as exc:
            if exc.import_error:  # the file does not import: nothing runs
                raise
            # The submission's (ii) fails (graded there): use the reference's.
            folder = retrain_folder(w, "ref")
            facts = w.call(probes.saved_full_model, folder, *separable_bottlenecks(), whole=False,
                           images=images)
        model = saved_full_model(folder)
        own = np.asarray(facts["own"], np.float64)
        got = np.asarray(model(images), np.float64)
        assert got.shape == own.shape and np.allclose(got, own, atol=bars_p2.FULL_MODEL_ATOL), (
            f"your classifier gives {np.round(own[0], 4).tolist()} for the first image's "
            f"features, the full model gives {np.round(got[0], 4).tolist()}")


# ---- (vi) classify ---------------------------------------------------------------------------

def colour_folder(root):
    """Images whose mean colour decides the colour model's class; returns the misclassified."""
    blue = (0, 0, 255)
    plan = {"cat": [RED, RED, GREEN, RED], "dog": [GREEN, blue, GREEN],
            "neg": [blue, blue, RED]}
    wrong = set()
    predicted = {RED: "cat", GREEN: "dog", blue: "neg"}
    for label, colours in plan.items():
        for k, colour in enumerate(colours):
            name = f"{label}_{k:02d}.jpg"
            write_image(root / label / name, noise_image(72, 96, seed=k, base=colour, spread=10))
            if predicted[colour] != label:
                wrong.add(name)
    return wrong, sum(map(len, plan.values()))


def run_classify():
    """classify(colour_classifier(), folder) in the worker of 2.vi: what it printed, the
    misclassified file names, the number of images."""
    w = kit.worker("2.vi")
    folder = w.new_dir("test")
    wrong, n = colour_folder(folder)
    w.call(probes.classify_colour_folder, folder)
    return w.printed, wrong, n


SENTENCE_VI = ("Problem 2 (vi): classify must classify every image of the test folder, print "
               "the filename of each misclassified image, and compute the number of test "
               "images and the accuracy that the given code prints.")


@pytest.mark.part("2.vi", points=2)
def test_classify_prints_count_and_accuracy():
    with explain(SENTENCE_VI):
        out, wrong, n = run_classify()
        m = re.search(r"Evaluated on (\d+) samples", out)
        assert m and int(m.group(1)) == n, (
            f"{n} test images: expected 'Evaluated on {n} samples.', printed "
            f"{m.group(0) if m else 'no such line'!r}")
        m = re.search(r"Accuracy: ([0-9.]+)\s*%", out)
        assert m, f"expected 'Accuracy: X%' in the output:\n{out[-1500:]}"
        expected = 100.0 * (n - len(wrong)) / n
        assert abs(float(m.group(1)) - expected) <= bars_p2.PRINTED_ACCURACY_TOL, (
            f"{n - len(wrong)} of {n} images are classified right: the accuracy is "
            f"{expected:.1f}%, printed {m.group(1)}%")


@pytest.mark.part("2.vi", points=2)
def test_classify_prints_exactly_the_misclassified_files():
    with explain(SENTENCE_VI):
        out, wrong, _ = run_classify()
        printed = set(re.findall(r"(?:cat|dog|neg)_\d\d\.jpg", out))
        assert printed == wrong, (f"the misclassified images are {sorted(wrong)}; printed: "
                                  f"{sorted(printed)}")


# ---- (vii) brute force -----------------------------------------------------------------------

SENTENCE_VII = ("Problem 2 (vii): compute_brute_force_classification must return an "
                "(nH, nW, 3) array of class probabilities, entry (i, j) for the window in row i "
                "(from the top) and column j (from the left) of an nH x nW grid over the image, "
                "each window padded, resized to the network input and classified.")


@pytest.mark.part("2.vii", points=1)
def test_brute_force_shape_and_probabilities():
    w = kit.worker("2.vii")
    with explain(SENTENCE_VII):
        path = write_image(w.new_dir("image") / "img.jpg", smooth_image(120, 200, seed=4))
        head = random_head(scale=2.0)
        for nH, nW in [(3, 5), (8, 8)]:
            out = np.asarray(w.call(probes.brute_force, path, *head, nH, nW))
            assert out.shape == (nH, nW, 3), f"nH={nH}, nW={nW}: expected shape ({nH}, {nW}, 3), got {out.shape}"
            assert is_probability(out), (
                f"nH={nH}, nW={nW}: each window's entry must be class probabilities (>= 0, sum "
                f"1); sums range {out.sum(-1).min():.3f}..{out.sum(-1).max():.3f}, min {out.min():.3f}")
            assert windows_differ(out), (
                f"nH={nH}, nW={nW}: every window got the same probabilities {np.round(out[0, 0], 4).tolist()} "
                "on an image whose windows differ: each window must be classified")


@pytest.mark.part("2.vii", points=2)
def test_brute_force_windows_are_preprocessed_like_the_training_images():
    w = kit.worker("2.vii")
    with explain(SENTENCE_VII):
        # A flat colour (drawn per grading): every window, padded and resized any way, is that
        # colour, so the inner windows' probabilities must be the whole image's, computed here
        # on the trusted side from the same stand-in.
        colour = tuple(int(c) for c in kit.hidden_rng("brute-force-flat").integers(30, 226, 3))
        path = write_image(w.new_dir("image") / "flat.jpg", np.full((120, 160, 3), colour, np.uint8))
        kernel, bias = random_head(seed=3, scale=2.0)
        out = np.asarray(w.call(probes.brute_force, path, kernel, bias, 5, 5), np.float64)
        assert out.shape == (5, 5, 3), f"nH=5, nW=5: expected shape (5, 5, 3), got {out.shape}"
        want = softmax(pooled_scores(tiny_base(), path, kernel, bias))
        inner = out[1:4, 1:4].reshape(-1, 3)  # no padding up to a whole window reaches the border
        err = np.abs(inner - want).max(axis=1)
        worst = inner[int(err.argmax())]
        if is_probability(inner):
            mistake = ("the windows are not preprocessed like the training images: resize them "
                       "and normalise them with normalize_resize_image (x / 127.5 - 1), not raw "
                       "0-255 pixels or x / 255")
        else:
            mistake = "the entries are not the model's class probabilities"
        assert err.max() <= bars_p2.BRUTE_FLAT_TOL, (
            f"on an image of one colour every window must get the probabilities of the whole "
            f"image, {np.round(want, 4).tolist()}; an inner window got "
            f"{np.round(worst, 4).tolist()}: {mistake}")


def planted_cells(rng, grid, border):
    """Where a red and a green pattern go (in that order), drawn per grading so that no code
    can know them beforehand: `border` cells or more from the image's edges, at least 3 cells
    apart; on a square grid off its diagonal (a grid read with its rows and columns swapped
    would find a pattern at (i, i) where it is)."""
    inner = [(i, j) for i in range(border, grid[0] - border) for j in range(border, grid[1] - border)
             if i != j or grid[0] != grid[1]]
    while True:
        a, b = (inner[k] for k in rng.choice(len(inner), 2, replace=False))
        if max(abs(a[0] - b[0]), abs(a[1] - b[1])) >= 3:
            return {a: RED, b: GREEN}


@pytest.mark.part("2.vii", points=3)
def test_brute_force_finds_the_window_holding_a_pattern():
    w = kit.worker("2.vii")
    with explain(SENTENCE_VII):
        # Patterns two windows away from the border: with any padding up to a whole window,
        # no window around them is clipped by the border (a clipped window would see more).
        grid = (6, 8)
        # 2 cells off the edges: a window padded by a whole window on each side (a variant)
        # is cut by the image's edge nearer than that, and a cut window holds more pattern.
        cells = planted_cells(kit.hidden_rng("brute-force-cells"), grid, 2)
        path = write_image(w.new_dir("image") / "planted.jpg",
                           planted_image(240, 320, cells, grid), quality=100)
        out = np.asarray(w.call(probes.brute_force, path, *colour_head(), *grid, base="colour"))
        assert out.shape == (6, 8, 3), f"nH=6, nW=8: expected shape (6, 8, 3), got {out.shape}"
        for (i, j), k in zip(cells, (0, 1)):
            scores = out[:, :, k]
            label = LABELS[k]
            top = tuple(int(v) for v in np.unravel_index(scores.argmax(), scores.shape))
            # Padded by a whole window, a neighbour sees as much of the pattern: a tie is fine.
            assert scores[i, j] >= scores.max() - bars_p2.BRUTE_TIE, (
                f"a {label} pattern fills window (row {i}, column {j}) of a 6 x 8 grid, but "
                f"the highest {label} probability is at {top}:\n{np.round(scores, 2)}")
            # Windows two or more cells away never overlap the pattern (padding <= one window).
            assert far_score(scores, (i, j)) < scores[i, j] - bars_p2.BRUTE_FAR_GAP, (
                f"windows far from the {label} pattern at (row {i}, column {j}) score as high "
                f"as the one holding it:\n{np.round(scores, 2)}")


# ---- (x) convolutional KxK -----------------------------------------------------------------

SENTENCE_X = ("Problem 2 (x): compute_convolutional_KxK_classification must run the base model "
              "once up to its last convolution ([1, K, K, L]), reshape that to [K*K, L] and run "
              "it through the trained classifier, giving (K, K, 3): region (i, j) is row i, "
              "column j of the last convolution's grid.")

def check_linearity(w, layout, base, kernel, bias, path):
    out = np.asarray(w.call(probes.conv_regions, path, kernel, bias, layout=layout))
    assert out.shape == (K, K, 3), f"expected shape ({K}, {K}, 3), got {out.shape}"
    pooled_logits = pooled_scores(base, path, kernel, bias)
    # Global average pooling is linear: the mean of the K*K regions' logits is the logits
    # of the whole image (up to a constant across classes for log-probabilities). Mistakes
    # that only permute regions keep the mean: the planted-pattern test catches those.
    _, d = region_offsets(out, pooled_logits)
    assert np.allclose(d, 0.0, atol=bars_p2.CONV_TOL * max(1.0, np.abs(pooled_logits).max())), (
        "the mean over the K*K regions of the classifier's scores must equal the scores of "
        f"the whole (pooled) image {np.round(pooled_logits, 3).tolist()}; they differ by "
        f"{np.round(d, 4).tolist()}"
        + (" (each region's row sums to 1 nowhere: a softmax over the regions or over the whole "
           "map instead of over the 3 classes?)" if np.all(out >= 0) and not is_probability(out)
           else " (the base fed the resized_patch the given code prepares? the regions' "
                "features kept apart by the reshape?)"))


@pytest.mark.part("2.x", points=2)
def test_conv_regions_average_to_the_whole_image():
    w = kit.worker("2.x")
    with explain(SENTENCE_X):
        path = write_image(w.new_dir("image") / "img.jpg", smooth_image(200, 260, seed=6))
        base = tiny_base()  # the worker's stand-in (same seed): the test's expected values
        kernel, bias = random_head(scale=2.0)
        on_some_layout(lambda k: check_linearity(w, k, base, kernel, bias, path))


@pytest.mark.part("2.x", points=3)
def test_conv_region_holding_a_pattern_scores_highest():
    w = kit.worker("2.x")
    with explain(SENTENCE_X):
        cells = planted_cells(kit.hidden_rng("conv-cells"), (K, K), 1)
        # 296 = 8 cells of 37 pixels: the image's cells are the last convolution's regions.
        path = write_image(w.new_dir("image") / "planted.jpg",
                           planted_image(296, 296, cells, (8, 8), margin=True))
        kernel, bias = colour_head()

        def check(layout):
            out = np.asarray(w.call(probes.conv_regions, path, kernel, bias, base="colour",
                                    layout=layout))
            assert out.shape == (K, K, 3), f"expected shape ({K}, {K}, 3), got {out.shape}"
            for (i, j), k in zip(cells, (0, 1)):
                scores = out[:, :, k]
                top = tuple(int(v) for v in np.unravel_index(scores.argmax(), scores.shape))
                assert top == (i, j), (
                    f"a {LABELS[k]} pattern fills region (row {i}, column {j}), the highest "
                    f"{LABELS[k]} score is at {top}")

        on_some_layout(check)


# ---- (xii) saliency ------------------------------------------------------------------------

SENTENCE_XII = ("Problem 2 (xii): compute_and_plot_saliency must compute the saliency map of "
                "Simonyan et al., section 3.1, for the top class: M_ij = max over the colour "
                "channels c of |w_ijc|, w the gradient of the top class's score (the "
                "\"classifier\" output before the softmax) with respect to the image.")


def run_saliency(w, path, kernel, bias, seed, layout, base):
    """compute_and_plot_saliency in the worker of 2.xii, run from a fresh folder's Problem_2/
    (the plot goes to ../plots/saliency.png): (M, top_class)."""
    top = w.new_dir("saliency", writable=True)
    (top / "Problem_2").mkdir()
    got = w.call(probes.saliency, path, top / "Problem_2", kernel, bias, seed=seed, layout=layout)
    same_stand_in(got["base_sum"], base)
    assert (top / "plots" / "saliency.png").is_file(), "no plot at ../plots/saliency.png"
    return np.asarray(got["M"], np.float64), int(np.asarray(got["top_class"]))


def check_saliency(w, layout, base, seed, kernel, bias, path, raw):
    M, top_class = run_saliency(w, path, kernel, bias, seed, layout, base)
    h, w = raw.shape[:2]
    assert M.ndim == 2 and M.shape in {(h, w), (IMG_SIZE, IMG_SIZE)}, (
        f"M must be a 2-D map of the image's size {(h, w)} or the network input's "
        f"{(IMG_SIZE, IMG_SIZE)}, got shape {M.shape}")
    assert np.all(M >= 0), f"M_ij = max_c |w_ijc| is never negative; min(M) = {M.min():.3g}"
    logits = pooled_scores(base, path, kernel, bias)
    assert top_class == int(np.argmax(logits)), (
        f"the top class is {int(np.argmax(logits))} (the scores are "
        f"{np.round(logits, 3).tolist()}), got {top_class}")
    rel, got, ref = saliency_rel_error(M, top_class, base, kernel, bias, path, raw)
    assert rel <= bars_p2.SALIENCY_TOL, (
        "M does not match a finite-difference estimate of max_c |d score / d pixel| for the "
        f"top class's pre-softmax score (relative difference {rel:.1%}, the bar is "
        f"{bars_p2.SALIENCY_TOL:.0%}):\n"
        f"  M at sampled pixels: {np.round(got / max(np.abs(got).max(), 1e-30), 3)}\n"
        f"  finite differences:  {np.round(ref / max(ref.max(), 1e-30), 3)}")


@pytest.mark.part("2.xii", points=1)
def test_saliency_map_shape_sign_and_top_class():
    w = kit.worker("2.xii")
    with explain(SENTENCE_XII):
        raw = smooth_image(48, 64, seed=8)
        path = write_image(w.new_dir("image") / "img.jpg", raw)
        base = tiny_base()
        kernel, bias = random_head(seed=1, scale=2.0)
        M, top_class = run_saliency(w, path, kernel, bias, 0, 0, base)
        assert M.ndim == 2 and M.shape in {(48, 64), (IMG_SIZE, IMG_SIZE)}, (
            f"M must be a 2-D map of the image's size (48, 64) or the network input's "
            f"{(IMG_SIZE, IMG_SIZE)}, got shape {M.shape}")
        assert np.all(M >= 0) and M.max() > 0, (
            f"M_ij = max_c |w_ijc| is >= 0 and not all zero; got min {M.min():.3g}, "
            f"max {M.max():.3g}")
        logits = pooled_scores(base, path, kernel, bias)
        assert top_class == int(np.argmax(logits)), (
            f"the top class is {int(np.argmax(logits))} (the scores are "
            f"{np.round(logits, 3).tolist()}), got {top_class}")


@pytest.mark.part("2.xii", points=3)
def test_saliency_matches_finite_differences_of_the_top_score():
    w = kit.worker("2.xii")
    with explain(SENTENCE_XII):
        path = w.new_dir("image") / "img.jpg"
        write_image(path, smooth_image(48, 64, seed=9), quality=100)
        raw = np.asarray(tf.io.decode_jpeg(tf.io.read_file(str(path)), channels=3))
        base = tiny_base(seed=2)
        kernel, bias = random_head(seed=2, scale=2.0)
        on_some_layout(lambda k: check_saliency(w, k, base, 2, kernel, bias, path, raw))


def saved_full_model(folder):
    """retrain()'s trained_models/trained.keras in a worker's folder, read as untrusted data (no
    link followed, its HDF5 checked) and loaded in safe mode."""
    from grader import artifacts
    data = kit.read_output(folder, "trained_models/trained.keras")
    try:
        return artifacts.load_keras(data)
    except Exception as exc:  # noqa: BLE001 (any error of the file is the submission's)
        raise AssertionError(f"trained_models/trained.keras does not load in safe mode: "
                             f"{type(exc).__name__}: {exc}"[:1500]) from None
