"""Self-checks of Problem 2 for students (shipped): outcomes only, no solutions.

    pytest tests/problem_2

Small stand-in networks (tests/problem_2/p2_support.py) replace Inception-v3, so these
run in seconds and need no download. The grading suite checks more than this. The probes that
call your code (tests/problem_2/probes_p2.py) build the networks; the bars the checks share with
the graders' tests are in tests/problem_2/bars_p2.py.
"""
import re

import numpy as np
import pytest

import kit
from kit import explain
from problem_2 import bars_p2, probes_p2
from problem_2.p2_support import (BOTTLENECK, IMG_SIZE, K, RED, colour_head, far_score,
                                  is_probability, labelled_batch, make_class_folders, noise_image,
                                  output_kind, planted_image, pooled_scores, random_head,
                                  read_normalised, region_offsets, saliency_rel_error,
                                  same_stand_in, separable_bottlenecks, smooth_image, softmax,
                                  tiny_base, windows_differ, write_image)

tf = pytest.importorskip("tensorflow")
keras = pytest.importorskip("keras")


@pytest.mark.part("2.i", points=1)
def test_bottleneck_dataset_has_one_vector_and_label_per_image():
    with explain("Problem 2 (i): get_bottleneck_dataset must return a data set of (bottleneck "
                 "vector, one-hot label) pairs, one per image, and the number of images."):
        w = kit.part("2.i")
        folder = w.new_dir("train")
        make_class_folders(folder, per_class=(2, 1, 2))
        # Two images per forward pass: three batches, the last one short.
        got = w.call(probes_p2.bottleneck_pairs, folder, filters=5, batch_size=2)
        assert int(got["n"]) == 5, f"it returned the count {got['n']}, for 5 images"
        pairs = got["pairs"]
        assert len(pairs) == 5, f"the data set holds {len(pairs)} pairs, for 5 images"
        shape = np.shape(pairs[0][0])
        assert np.reshape(pairs[0][0], -1).shape == (5,), (
            f"the first bottleneck vector has shape {shape}; the check's base network gives "
            "5 values per image")
        labels = [int(np.argmax(p[1])) for p in pairs]
        assert labels == [0, 0, 1, 2, 2], (
            f"the labels' classes are {labels}, expected [0, 0, 1, 2, 2] (cat, cat, dog, neg, neg: "
            "the order of LABELS and of the images)")
        # Each vector is the base's output for its own image (computed here).
        base = tiny_base(filters=5)
        paths = [folder / label / f"{label}_{k:02d}.jpg" for label, n in zip(("cat", "dog", "neg"), (2, 1, 2))
                 for k in range(n)]
        want = np.asarray(base.predict_on_batch(np.stack([read_normalised(p) for p in paths])), np.float64)
        vectors = np.stack([np.reshape(p[0], -1) for p in pairs]).astype(np.float64)
        off = np.abs(vectors - want).max(axis=1)
        assert off.max() < bars_p2.BOTTLENECK_ATOL, (
            f"the vectors differ from the base's outputs for their images by up to "
            f"{np.round(off, 4).tolist()} (image by image): images and labels from different "
            "batches (next() called twice?)")


@pytest.mark.part("2.vi", points=1)
def test_classify_prints_count_and_accuracy():
    with explain("Problem 2 (vi): classify must print the filename of each misclassified test "
                 "image, and compute the number of images and the accuracy the given code prints."):
        w = kit.part("2.vi")
        folder = w.new_dir("test")
        for label, colour in [("cat", RED), ("dog", RED), ("neg", (0, 0, 255))]:
            write_image(folder / label / f"{label}_00.jpg", noise_image(50, 60, base=colour))
        w.call(probes_p2.classify_colour_folder, folder)
        out = w.printed
        shown = "\n".join(out.strip().splitlines()[-6:]) or "(nothing)"
        assert "Evaluated on 3 samples." in out, (
            f"for 3 test images it printed:\n{shown}\n(expected \"Evaluated on 3 samples.\")")
        assert re.search(r"Accuracy: 6[67](\.\d+)?%", out), (
            f"the model gets 2 of the 3 images right (66.7%); it printed:\n{shown}")
        assert "dog_00.jpg" in out and "cat_00.jpg" not in out, (
            f"only dog_00.jpg is misclassified (the model calls it a cat); it printed:\n{shown}")


@pytest.mark.part("2.vii", points=1)
def test_brute_force_gives_probabilities_per_window():
    with explain("Problem 2 (vii): compute_brute_force_classification must return an (nH, nW, 3) "
                 "array of class probabilities, one entry per window of an nH x nW grid."):
        w = kit.part("2.vii")
        path = write_image(w.new_dir("image") / "img.jpg", smooth_image(90, 150))
        out = np.asarray(w.call(probes_p2.brute_force_mean_colour, path, 3, 5))
        assert out.shape == (3, 5, 3), f"nH=3, nW=5: shape {out.shape}, expected (3, 5, 3)"
        assert is_probability(out), (
            f"each window's entry must be class probabilities (>= 0, summing to 1); the sums "
            f"range {out.sum(-1).min():.4f}..{out.sum(-1).max():.4f}, min {out.min():.4f}")
        assert windows_differ(out), (
            f"every window got the same probabilities {np.round(out[0, 0], 4).tolist()} on an image "
            "whose windows differ in colour: each window must be classified")


@pytest.mark.part("2.vii", points=1)
def test_brute_force_windows_are_normalised_like_the_training_images():
    with explain("Problem 2 (vii): each window must be resized to the network input and "
                 "normalised as the training images are (normalize_resize_image: x / 127.5 - 1) "
                 "before the model classifies it."):
        # One flat colour: every window, padded and resized any way, is that colour, so the
        # interior windows' probabilities are those of the whole image, computed here.
        w = kit.part("2.vii")
        path = write_image(w.new_dir("image") / "flat.jpg", np.full((100, 150, 3), (200, 90, 40), np.uint8))
        kernel, bias = random_head(seed=3, scale=2.0)
        out = np.asarray(w.call(probes_p2.brute_force, path, kernel, bias, 5, 5), np.float64)
        assert out.shape == (5, 5, 3), f"nH=5, nW=5: shape {out.shape}, expected (5, 5, 3)"
        want = softmax(pooled_scores(tiny_base(), path, kernel, bias))
        inner = out[1:4, 1:4].reshape(-1, 3)  # windows that no padding up to a window clips
        worst = int(np.abs(inner - want).max(axis=1).argmax())
        assert np.allclose(inner, want, atol=bars_p2.BRUTE_FLAT_TOL), (
            f"on an image of one colour every window must get the image's probabilities "
            f"{np.round(want, 4).tolist()}; an inner window got {np.round(inner[worst], 4).tolist()} "
            "(raw 0-255 pixels, or / 255, or scores instead of probabilities?)")


@pytest.mark.part("2.vii", points=1)
def test_brute_force_window_order_is_rows_then_columns():
    with explain("Problem 2 (vii): entry (i, j) must be the window in row i (from the top) and "
                 "column j (from the left) of the nH x nW grid."):
        w = kit.part("2.vii")
        cell = (2, 4)
        path = write_image(w.new_dir("image") / "red.jpg",
                           planted_image(250, 350, {cell: RED}, (5, 7)), quality=100)
        out = np.asarray(w.call(probes_p2.brute_force_mean_colour, path, 5, 7), np.float64)
        assert out.shape == (5, 7, 3), f"nH=5, nW=7: shape {out.shape}, expected (5, 7, 3)"
        cat = out[:, :, 0]
        top = tuple(int(v) for v in np.unravel_index(cat.argmax(), cat.shape))
        # Padded by up to a whole window, a neighbour may see as much red: a tie is fine, a
        # window two cells away sees none.
        far = far_score(cat, cell)
        assert cat[cell] >= cat.max() - bars_p2.BRUTE_TIE and far < cat[cell] - bars_p2.BRUTE_FAR_GAP, (
            f"a red (cat) patch fills window (row {cell[0]}, column {cell[1]}) of a 5 x 7 grid; "
            f"the cat probability is highest at {top}, {cat[cell]:.3f} at the patch, up to "
            f"{far:.3f} two windows away:\n{np.round(cat, 2)}")


SENTENCE_X = ("Problem 2 (x): compute_convolutional_KxK_classification must run the base model "
              "once to its last convolution [1, K, K, L], reshape that to [K*K, L] (region "
              "(i, j): row i, column j) and run it through the trained classifier (its softmax "
              "included, or the scores before it), giving (K, K, 3).")


@pytest.mark.part("2.x", points=1)
def test_conv_regions_average_to_the_whole_image():
    with explain(SENTENCE_X):
        w = kit.part("2.x")
        path = write_image(w.new_dir("image") / "img.jpg", smooth_image(200, 260, seed=6))
        kernel, bias = random_head(seed=4, scale=2.0)
        out = np.asarray(w.call(probes_p2.conv_regions, path, kernel, bias), np.float64)
        assert out.shape == (K, K, 3), f"shape {out.shape}, expected ({K}, {K}, 3)"
        # Global average pooling is linear: the mean over the regions of the classifier's
        # scores is the whole image's scores (for log-probabilities, up to a constant).
        pooled = pooled_scores(tiny_base(), path, kernel, bias)
        mean, d = region_offsets(out, pooled)
        assert np.allclose(d, 0.0, atol=bars_p2.CONV_TOL * max(1.0, np.abs(pooled).max())), (
            f"the mean over the {K * K} regions of your scores (log-probabilities for "
            f"probabilities) is {np.round(mean, 4).tolist()}, the whole image's scores are "
            f"{np.round(pooled, 4).tolist()}: they must differ by the same constant for every "
            f"class, they differ by {np.round(mean - pooled, 4).tolist()} (a softmax over the "
            "regions instead of the classes, or the regions' features mixed by the reshape?)")


@pytest.mark.part("2.x", points=1)
def test_conv_region_order_is_rows_then_columns():
    with explain(SENTENCE_X):
        w = kit.part("2.x")
        cell = (2, 5)  # 296 = 8 cells of 37 pixels: the image's cells are the regions
        path = write_image(w.new_dir("image") / "red.jpg",
                           planted_image(296, 296, {cell: RED}, (K, K)), quality=100)
        out = np.asarray(w.call(probes_p2.conv_regions, path, *colour_head(), base="colour"), np.float64)
        assert out.shape == (K, K, 3), f"shape {out.shape}, expected ({K}, {K}, 3)"
        cat = out[:, :, 0]
        top = tuple(int(v) for v in np.unravel_index(cat.argmax(), cat.shape))
        assert top == cell, (f"a red (cat) patch fills region (row {cell[0]}, column {cell[1]}); "
                             f"your cat score is highest at {top}:\n{np.round(cat, 2)}")


@pytest.mark.part("2.xii", points=1)
def test_saliency_is_the_gradient_of_the_top_score():
    with explain("Problem 2 (xii): compute_and_plot_saliency must return (M, top_class): "
                 "M_ij = max over the colour channels c of |w_ijc|, w the gradient of the top "
                 "class's score (the \"classifier\" output before the softmax) with respect to "
                 "the image (or the network input), and plot it."):
        w = kit.part("2.xii")
        path = write_image(w.new_dir("image") / "img.jpg", smooth_image(48, 64, seed=9), quality=100)
        raw = np.asarray(tf.io.decode_jpeg(tf.io.read_file(str(path)), channels=3), np.float64)
        kernel, bias = random_head(seed=2, scale=2.0)
        got = w.call(probes_p2.saliency, path, kernel, bias)
        base = tiny_base()
        same_stand_in(got["base_sum"], base)
        assert got["plot"], "no plot at ../plots/saliency.png"
        M, top_class = np.asarray(got["M"], np.float64), int(np.asarray(got["top_class"]))
        scores = pooled_scores(base, path, kernel, bias)
        assert top_class == int(np.argmax(scores)), (
            f"the scores are {np.round(scores, 3).tolist()}: the top class is "
            f"{int(np.argmax(scores))}, you returned {top_class}")
        assert M.shape in {(48, 64), (IMG_SIZE, IMG_SIZE)}, (
            f"M has shape {M.shape}; expected the image's (48, 64) or the network input's "
            f"{(IMG_SIZE, IMG_SIZE)}")
        assert M.min() >= 0, f"M_ij = max_c |w_ijc| is never negative; your M has min {M.min():.3g}"

        # Any positive scale of M shows the same map: compared after the best scale.
        rel, mine, ref = saliency_rel_error(M, top_class, base, kernel, bias, path, raw, n_pixels=12)
        assert rel <= bars_p2.SALIENCY_TOL, (
            f"at 12 pixels, M (scaled to a maximum of 1) is {np.round(mine / max(mine.max(), 1e-30), 3).tolist()}; "
            f"finite differences of the top class's score give max_c |d score / d pixel| = "
            f"{np.round(ref / ref.max(), 3).tolist()} (a relative difference of {rel:.0%}, the bar is "
            f"{bars_p2.SALIENCY_TOL:.0%})")


SENTENCE_II = ("Problem 2 (ii): the linear classifier must be one Dense layer named \"classifier\" "
               "with one output per label on the bottleneck vectors, then the activation that "
               "turns its scores into probabilities, with a loss (the cross-entropy of those "
               "probabilities) and a metric (the accuracy over the 3 classes) that fit its output.")


@pytest.mark.part("2.ii", points=1)
def test_classifier_loss_and_metric_fit_its_output():
    with explain(SENTENCE_II):
        # Scores chosen here (kernel 2 * identity on the first 3 features); the argmax is the
        # right class for exactly 6 of the 12 vectors.
        scores, classes, xb = labelled_batch(np.random.default_rng(5))
        yb = np.eye(3, dtype=np.float32)[classes]
        got = kit.part("2.ii").call(probes_p2.classifier_loss_metric, *separable_bottlenecks(4),
                                    2.0 * np.eye(BOTTLENECK, 3, dtype=np.float32), xb, yb)
        assert got["found"], 'no layer named "classifier" in the model given to fit_classifier'
        n = BOTTLENECK * 3 + 3
        assert got["params"] == n, (f"the classifier has {got['params']} parameters; a Dense layer "
                                    f"from {BOTTLENECK} features to 3 labels has {n}")
        out = np.asarray(got["out"], np.float64)
        p = softmax(scores)
        assert out.shape == (12, 3), f"12 vectors gave an output of shape {out.shape}, expected (12, 3)"
        kind = output_kind(out, scores)  # "probabilities" or "logits"
        if kind is None:
            pytest.fail(f"the model's output for the first vector is {np.round(out[0], 4).tolist()}: "
                        f"neither its classifier's scores {np.round(scores[0], 4).tolist()} nor their "
                        f"softmax {np.round(p[0], 4).tolist()}")
        cross_entropy = float(np.mean(-np.log(p[np.arange(12), classes])))
        loss = float(np.mean(np.asarray(got["loss"], np.float64)))
        assert abs(loss - cross_entropy) <= bars_p2.LOSS_REL_TOL * max(1.0, cross_entropy), (
            f"the model outputs {kind}; the loss on that output is {loss:.4f}, the cross-entropy "
            f"of the class probabilities it stands for is {cross_entropy:.4f} (a loss told the "
            "output is logits when it is probabilities, the reverse, or a binary loss)")
        metrics = {k: float(v) for k, v in got["metrics"].items() if k != "loss"}
        assert len(metrics) == 1, f"one metric expected, model.evaluate gave {sorted(metrics)}"
        (name, value), = metrics.items()
        assert abs(value - 0.5) <= bars_p2.METRIC_TOL, (
            f"the model picks the right class for 6 of 12 vectors (accuracy 0.5), the metric "
            f"{name!r} gave {value:.4f}")


@pytest.mark.part("2.iii", points=1)
def test_full_model_is_your_classifier_on_the_base():
    with explain("Problem 2 (iii): the full model (saved by retrain()) must be the base model "
                 "followed by your trained classifier of part (ii), its activation included."):
        images = np.random.default_rng(4).uniform(-1, 1, (3, IMG_SIZE, IMG_SIZE, 3)).astype(np.float32)
        w = kit.part("2.iii")
        own_ii = True
        try:  # your (iii) with your own (ii): the full model must end as your classifier does
            got = w.call(probes_p2.saved_full_model, *separable_bottlenecks(4), images)
        except kit.SubmissionRaised as exc:
            if getattr(exc, "import_error", True):  # here, in your process: your error as it is
                raise
            # Graded, with a (ii) that raises (graded there): (iii) beside the course's (ii).
            own_ii = False
            got = w.call(probes_p2.saved_full_model, *separable_bottlenecks(4), images, whole=False)
        base = tiny_base()
        same_stand_in(got["base_sum"], base)
        assert got["saved"] is not None, "retrain() saved no model at trained_models/trained.keras"
        saved, own = (np.asarray(got[k], np.float64) for k in ("saved", "own"))
        if own_ii:
            assert saved.shape == own.shape and np.allclose(saved, own, atol=bars_p2.FULL_MODEL_ATOL), (
                f"for the first image the full model gives {np.round(saved[0], 4).tolist()}, your "
                f"classifier model of part (ii) on the base's features gives "
                f"{np.round(own[0], 4).tolist()} (its activation left out or added? a new layer "
                "instead of the trained one?)")
        else:
            assert got["weights"] is not None, 'no layer named "classifier"'
            kernel, bias = [np.asarray(v, np.float64) for v in got["weights"]]
            logits = np.asarray(base(images), np.float64) @ kernel + bias
            assert saved.shape == (3, 3) and output_kind(saved, logits), (
                f"for the first image the full model gives {np.round(saved[0], 4).tolist()}; the "
                f"trained classifier on the base's features gives the probabilities "
                f"{np.round(softmax(logits[:1])[0], 4).tolist()}")
