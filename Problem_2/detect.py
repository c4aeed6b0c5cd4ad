"""Problem 2 (vii), (x), (xii): object detection three ways with the retrained classifier.

    python detect.py --scheme brute --image datasets/catswithdogs/<image>.jpg
    python detect.py --scheme conv --image datasets/catswithdogs/<image>.jpg
    python detect.py --scheme saliency --image datasets/test/<class>/<image>.jpg

brute and conv plot class probability maps to ../plots/detect.png (and keep each scheme's
own copy: ../plots/detect_brute.png, ../plots/detect_conv.png, for the write-up), saliency
plots the saliency map to ../plots/saliency.png. Needs trained_models/trained.keras (run
retrain.py).
"""
import os

from arguments import detect_args

if __name__ == "__main__":
    detect_args()  # --help and a wrong option answer before TensorFlow loads (seconds)

import utils  # noqa: E402,F401  (first: it loads TensorFlow without its start-up notices)
import matplotlib  # noqa: E402

if os.name != "nt" and not os.environ.get("DISPLAY") and not os.environ.get("MPLBACKEND"):
    matplotlib.use("Agg")  # no screen: plots are only written to files
import keras  # noqa: E402,F401
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import tensorflow as tf  # noqa: E402
from utils import (IMG_SHAPE, IMG_SIZE, LABELS, InputError, check_image_file,  # noqa: E402,F401
                   decode_jpeg, get_conv_model, get_logits_model, image_generator, in_folder,
                   load_trained_model, maybe_makedirs, normalize_image, normalize_resize_image,
                   resize_image, script_errors, untrained_note)

PROBLEM_DIR = os.path.dirname(os.path.abspath(__file__))
DETECT_PLOT = "../plots/detect.png"
# detect.png holds the last run's maps; the write-up needs both schemes', so each keeps a copy.
SCHEME_PLOTS = {"brute": "../plots/detect_brute.png", "conv": "../plots/detect_conv.png"}
SALIENCY_PLOT = "../plots/saliency.png"
# Written on every figure when set (main sets it for a model on an untrained backbone).
FIGURE_NOTE = None


def compute_brute_force_classification(model, image_path, nH=8, nW=8):
    """
    This function returns the probabilities of each window.
    Inputs:
        model: Model which is used
        image_path: path to the image to be analysed
        nH: number of windows in the vertical direction
        nW: number of windows in the horizontal direction
    Outputs:
        window_predictions: a (nH, nW, 3) np.array.
                            The last dim (size 3) is the probabilities
                            of each label (cat, dog, neg)
    HINT: normalize_resize_image  (from utils.py) will be useful here.
    HINT: The model takes a batch of images [batch, IMG_SIZE, IMG_SIZE, 3] and returns
          [batch, 3]: classify all nH * nW windows in one call (model.predict), not one
          call per window.
    """

    # H x W x 3 numpy array (3 for each RGB color channel)
    raw_image = decode_jpeg(image_path).numpy()

    ######### Your code starts here #########
    # Problem 2 (vii): cut the image into an nH x nW grid of windows, pad each window by a
    # margin of your choice (reduces convolutional edge effects), resize every window to
    # IMG_SIZE x IMG_SIZE, normalise it and classify all windows in one batch.
    # Window (i, j) is row i (from the top) and column j (from the left) of the grid.
    # Hint: tf.image.crop_and_resize cuts and resizes a list of boxes given in coordinates
    # relative to the image size ([y1, x1, y2, x2] in [0, 1]) in one call.
    padding = 0.25  # of a window, on each side
    rows, cols = np.meshgrid(np.arange(nH), np.arange(nW), indexing="ij")
    rows, cols = rows.ravel(), cols.ravel()
    boxes = np.stack([(rows - padding) / nH, (cols - padding) / nW,
                      (rows + 1 + padding) / nH, (cols + 1 + padding) / nW], axis=1)
    boxes = np.clip(boxes, 0.0, 1.0).astype(np.float32)
    normalized_image = normalize_image(raw_image)[tf.newaxis]
    windows = tf.image.crop_and_resize(normalized_image, boxes, np.zeros(nH * nW, np.int32),
                                       (IMG_SIZE, IMG_SIZE))
    window_predictions = model.predict(windows, batch_size=32, verbose=0).reshape(nH, nW, -1)
    ######### Your code ends here #########

    return window_predictions


def compute_convolutional_KxK_classification(model, image_path):
    """
    Computes probabilities for each window based on the convolution layer of Inception
    :param model:Model which is used
    :param image_path: Path to the image to be analysed
    :return: a (K, K, 3) array: the classification of each of the K x K image regions
    """
    raw_image = decode_jpeg(image_path).numpy()
    resized_patch = normalize_resize_image(raw_image, IMG_SIZE)
    # The base model (Inception-v3) up to its last convolution block (mixed10), whose
    # output [batch, K, K, L] feeds the global average pooling.
    conv_model = get_conv_model(model)

    ######### Your code starts here #########
    # Problem 2 (x): classify each of the K x K regions of the last convolution's output.
    # We want to use the output of the last convolution layer which has the shape
    # [batch, K, K, bottleneck_size].
    # First calculate K (from conv_model's output shape).
    # Keras 3: conv_model.output.shape is a tuple; a layer has no .output_shape (use
    # layer.output.shape).
    # Predict the output of the convolution layer for resized_patch using conv_model
    # (add the batch dimension).
    # Reshape it so that the K * K regions become a batch of bottleneck vectors.
    # Run that batch through the classifier: reuse the trained layers (weights) of model
    # that come after the base model (model.layers[1:]). Call the result predictionsKxK.
    K = conv_model.output.shape[1]
    conv_out = conv_model.predict_on_batch(resized_patch[tf.newaxis])
    predictionsKxK = tf.reshape(conv_out, (K * K, conv_out.shape[-1]))
    for layer in model.layers[1:]:  # the classifier and its softmax
        predictionsKxK = layer(predictionsKxK)
    ######### Your code ends here #########

    return np.reshape(predictionsKxK, [K, K, -1])


def compute_and_plot_saliency(model, image_path):
    """
    This function computes and plots the saliency plot.
    You need to compute the matrix M detailed in section 3.1 in
    K. Simonyan, A. Vedaldi, and A. Zisserman,
    "Deep inside convolutional networks: Visualising imageclassification models and saliency maps,"
    2013, Available at https://arxiv.org/abs/1312.6034.

    :param model: Model which is used
    :param image_path: Path to the image to be analysed
    :return: (M, top_class): the saliency map and the index of the predicted class
    """
    raw_image = tf.cast(decode_jpeg(image_path), tf.float32)
    # logits_model(images) gives the class scores before the softmax (utils.get_logits_model).
    logits_model = get_logits_model(model)

    with tf.GradientTape() as tape:
        tape.watch(raw_image)  # raw_image is a plain tensor: the tape records ops on it
        ######### Your code starts here #########
        # Problem 2 (xii): compute the saliency map M of section 3.1 for the top class.
        # This region runs inside the tape, which records the forward pass: normalise and
        # resize raw_image to the network input (normalize_resize_image; add the batch
        # dimension), get the class scores from logits_model, the top class (top_class, an
        # int) and its score (a scalar).
        # Then take the gradient w_ijc of that score with respect to raw_image with
        # tape.gradient (it may be called here, inside the `with` block: the tape stops
        # recording there) and reduce it to M_ij (a 2-D [H, W] map) as section 3.1 says.
        class_scores = logits_model(normalize_resize_image(raw_image, IMG_SIZE)[tf.newaxis])[0]
        top_class = int(tf.argmax(class_scores))
        top_score = class_scores[top_class]
        w_ijc = tape.gradient(top_score, raw_image)
        M = tf.reduce_max(tf.abs(w_ijc), axis=-1)
        ######### Your code ends here #########

    plt.figure()
    plt.subplot(2, 1, 1)
    plt.imshow(np.asarray(M))
    plt.title("Saliency with respect to predicted class %s" % LABELS[top_class])
    plt.subplot(2, 1, 2)
    plt.imshow(np.asarray(raw_image, np.uint8))  # the decoded image, not read a second time
    _save_and_show(SALIENCY_PLOT)
    return M, top_class


def plot_classification(image_path, classification_array, scheme=None):
    classification_array = np.asarray(classification_array)
    nH, nW, _ = classification_array.shape
    image_data = decode_jpeg(image_path).numpy()
    aspect_ratio = float(image_data.shape[0]) / image_data.shape[1]
    fig, axes = plt.subplots(2, 2, figsize=(8, 8 * aspect_ratio), layout="constrained")
    maps = axes.ravel()[:3]
    for k, (label, p) in enumerate(zip(LABELS, maps)):
        # One fixed 0-1 scale for all three maps, so that near-equal probabilities (an
        # untrained model: 0.33 everywhere) look flat instead of like detections.
        shown = p.imshow(classification_array[:, :, k], interpolation="none", cmap="jet",
                         vmin=0.0, vmax=1.0)
        p.set_title("%s probability" % label)
        p.set_aspect(aspect_ratio * nW / nH)
    fig.colorbar(shown, ax=maps.tolist(), shrink=0.8, label="probability (same scale in all maps)")
    axes[1, 1].imshow(image_data)
    _save_and_show(DETECT_PLOT, SCHEME_PLOTS.get(scheme))


def _save_and_show(path, copy=None):
    if FIGURE_NOTE:
        import textwrap

        plt.gcf().suptitle(textwrap.fill(FIGURE_NOTE, 75), color="red", fontsize=8,
                           fontweight="bold")
    maybe_makedirs(os.path.dirname(path))
    # The note also goes into the PNG's text, where tools/make_writeup.py reads it.
    metadata = {"Warning": FIGURE_NOTE} if FIGURE_NOTE else None
    for target in [path] + ([copy] if copy else []):
        plt.savefig(target, metadata=metadata)
    print(f"Plot saved to {os.path.abspath(path)}" + (f" (and {os.path.abspath(copy)})" if copy else ""))
    if matplotlib.get_backend().lower() != "agg":
        plt.show()
    plt.close()


def main(argv=None):
    flags = detect_args(argv)
    global FIGURE_NOTE
    with script_errors("detect.py"):
        check_image_file(flags.image)  # a wrong path fails before the model loads
        image = os.path.abspath(flags.image)  # relative to the current folder
        # trained_models/ and ../plots/ are relative to this script's folder.
        with in_folder(PROBLEM_DIR):
            model = load_trained_model()
            FIGURE_NOTE = untrained_note()
            if flags.scheme == "brute":
                plot_classification(image, compute_brute_force_classification(model, image, 8, 8),
                                    scheme="brute")
            elif flags.scheme == "conv":
                plot_classification(image, compute_convolutional_KxK_classification(model, image),
                                    scheme="conv")
            else:
                compute_and_plot_saliency(model, image)


if __name__ == "__main__":
    main()
