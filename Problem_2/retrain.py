"""Problem 2 (i)-(iii): retrain a linear classifier on top of a pre-trained Inception-v3.

    python retrain.py --image_dir datasets/train
    tensorboard --logdir=retrain_logs        # then open http://127.0.0.1:6006

Writes the full model to trained_models/trained.keras (classify.py and detect.py load it),
TensorBoard logs to retrain_logs/ and the bottleneck vectors to bottlenecks/ (a second run
skips their extraction), in this script's folder; see utils.py. Offline: --weights PATH (Keras's
Inception-v3 .h5 file), or --weights none for a smoke run (random features, near chance);
--weights stand-in swaps Inception-v3 for a small random CNN with its interface (seconds).
"""
import os

from arguments import STEPS, WEIGHTS_FILE, retrain_args  # noqa: F401

if __name__ == "__main__":
    retrain_args()  # --help and a wrong option answer before TensorFlow loads (seconds)

import utils  # noqa: E402,F401  (first: it loads TensorFlow without its start-up notices)
import keras  # noqa: E402
import numpy as np  # noqa: E402
import tensorflow as tf  # noqa: E402
from utils import (BOTTLENECK_DIR, IMG_SHAPE, IMG_SIZE, LABELS, InputError,  # noqa: E402,F401
                   bottleneck_cache_key, check_image_folder, create_base_model, decode_jpeg,
                   image_generator, in_folder, maybe_makedirs, normalize_image,
                   normalize_resize_image, resize_image, write_graph)

BATCH_SIZE = 100
lr = 0.01
LOG_DIR = "retrain_logs"
BOTTLENECK_BATCH_SIZE = 32  # images per forward pass of Inception-v3
PROBLEM_DIR = os.path.dirname(os.path.abspath(__file__))


def get_bottleneck_dataset(model, img_dir, img_size):
    """Run every image of img_dir/{cat,dog,neg}/ through model (the base network).

    Returns (tf.data.Dataset of (bottleneck vector, one-hot label) pairs, number of images).
    """
    # image_generator works like the ImageDataGenerator of TensorFlow's guide (see utils.py):
    # next(train_img_gen) gives the next batch (images, one-hot labels) as numpy arrays.
    train_img_gen = image_generator.flow_from_directory(
        img_dir,
        target_size=(img_size, img_size),
        shuffle=False,  # this is important for accessing filenames
        classes=LABELS,
        batch_size=BOTTLENECK_BATCH_SIZE,
    )
    progress = keras.utils.Progbar(train_img_gen.samples, unit_name="image")

    bottleneck_x_l = []
    bottleneck_y_l = []
    for i in range(len(train_img_gen)):
        ######### Your code starts here #########
        # Problem 2 (i): build the bottleneck data set, one batch of images per iteration.
        # next(train_img_gen) returns the next batch: images [batch, img_size, img_size, 3]
        # (already normalised) and their one-hot labels [batch, num_labels].
        # Append the bottleneck output of model for those images to bottleneck_x_l
        # (an array or tensor of shape [batch, bottleneck_size]) and the labels to
        # bottleneck_y_l. model.predict_on_batch runs the network in graph mode (fast).
        images, one_hot_labels = next(train_img_gen)
        bottleneck_x_l.append(model.predict_on_batch(images))
        bottleneck_y_l.append(one_hot_labels)
        ######### Your code ends here #########
        progress.update(min((i + 1) * train_img_gen.batch_size, train_img_gen.samples))

    bottleneck_ds = tf.data.Dataset.from_tensor_slices(
        (np.vstack(bottleneck_x_l).astype(np.float32), np.vstack(bottleneck_y_l).astype(np.float32))
    )

    return bottleneck_ds, train_img_gen.samples


def cached_bottleneck_dataset(model, image_dir, img_size, cache_dir=BOTTLENECK_DIR):
    """get_bottleneck_dataset(model, image_dir, img_size), read from cache_dir where an earlier
    run computed it for the same images and weights (utils.cached_bottlenecks)."""
    return utils.cached_bottlenecks(get_bottleneck_dataset, model, image_dir, img_size, cache_dir)


def fit_classifier(retrain_model, loss, metric, train_batches, steps):
    """Train retrain_model with SGD(lr), logging loss and accuracy per batch to LOG_DIR
    (utils.fit_logged: Keras's running means, run "train"; each batch's own, "train_per_batch")."""
    utils.fit_logged(retrain_model, loss, metric, train_batches, steps, lr, LOG_DIR)


def retrain(image_dir, weights="imagenet", steps=STEPS):
    # Create the base model from the pre-trained model InceptionV3
    base_model = create_base_model(weights)

    print("Generating Bottleneck Dataset... this may take some minutes.")
    bottleneck_train_ds, num_train = cached_bottleneck_dataset(base_model, image_dir, IMG_SIZE)
    # Repeated before batching: every batch holds BATCH_SIZE vectors (utils.PerBatchScalars).
    train_batches = bottleneck_train_ds.shuffle(10000).repeat().batch(BATCH_SIZE)
    print(f"Done generating Bottleneck Dataset ({num_train} images)")
    utils.summarize_base_model(base_model, LOG_DIR)  # in full: retrain_logs/base_model_summary.txt

    ######### Your code starts here #########
    # Problem 2 (ii): create a linear classifier which takes the bottleneck data as input.
    # 1. Get the size of the bottleneck vectors (and of the one-hot labels), e.g. from the
    #    first element of bottleneck_train_ds (next(iter(...)); a tensor's .shape).
    # 2. Define a new Keras model (functional API) that is a linear classifier:
    #   2.1 a keras.Input (retrain_input) of the bottleneck size
    #   2.2 the trainable Dense layer (retrain_layer) with one output per label; it MUST be
    #       named "classifier" (detect.py looks it up by this name)
    #   2.3 the activation that turns scores into probabilities (retrain_activation)
    #   2.4 the model from retrain_input to the probabilities (retrain_model)
    # 3. Define a loss (loss) and an evaluation metric (metric) for one-hot labels; the loss
    #    must fit what the model outputs (probabilities, unless you tell the loss otherwise).
    # Keras 3: shapes are tuples (keras.Input(shape=(n,)), not shape=n); a tensor's .shape is
    # a tuple already (no .get_shape().as_list()).
    bottleneck_x, bottleneck_y = next(iter(bottleneck_train_ds))
    retrain_input = keras.Input(shape=bottleneck_x.shape)
    retrain_layer = keras.layers.Dense(bottleneck_y.shape[-1], name="classifier")
    retrain_activation = keras.layers.Softmax()
    retrain_output = retrain_activation(retrain_layer(retrain_input))
    retrain_model = keras.Model(inputs=retrain_input, outputs=retrain_output)
    loss = keras.losses.CategoricalCrossentropy()
    metric = keras.metrics.CategoricalAccuracy()
    ######### Your code ends here #########

    fit_classifier(retrain_model, loss, metric, train_batches, steps)

    ######### Your code starts here #########
    # Problem 2 (iii): create the full model, from an image to class probabilities, with the
    # newly trained classifier. Stack base_model and the new layers with keras.Sequential
    # (base_model first: detect.py expects it at model.layers[0]). Call it model.
    # Keras 3: keras.Sequential takes a list of layers (or models); a keras.Input may only
    # come first in a Sequential, never in the middle.
    model = keras.Sequential([base_model, retrain_layer, retrain_activation])
    ######### Your code ends here #########

    # Saved compiled: classify.py may call model.evaluate on the loaded model.
    model.compile(optimizer=keras.optimizers.SGD(learning_rate=lr), loss=loss, metrics=[metric])
    write_graph(model, LOG_DIR)
    utils.save_full_model(model, weights, image_dir, steps, LOG_DIR)


def main(argv=None):
    flags = retrain_args(argv)
    weights = {"none": None, utils.STAND_IN: utils.STAND_IN}.get(flags.weights.lower(), flags.weights)
    if weights not in (None, "imagenet", utils.STAND_IN):
        weights = os.path.abspath(weights)  # user-given paths are relative to the cwd
    # The handout's paths (datasets/train, trained_models/, retrain_logs/, bottlenecks/) are
    # relative to this script's folder, wherever it is run from.
    image_dir = flags.image_dir or os.path.relpath(os.path.join(PROBLEM_DIR, "datasets", "train"))
    with utils.script_errors("retrain.py"):
        check_image_folder(image_dir, "--image_dir", "train")  # before Inception-v3 is built
        if weights not in (None, "imagenet", utils.STAND_IN) and not os.path.isfile(weights):
            raise InputError(f"weights file not found: {flags.weights}")
        image_dir = os.path.abspath(image_dir)  # before changing folders
        # Parts (ii) and (iii) run first on a stand-in bottleneck set (seconds): a mistake there
        # ends the script naming its part, before the extraction and the training (minutes).
        with in_folder(PROBLEM_DIR), utils.parts_rehearsed(globals()):
            retrain(image_dir, weights=weights, steps=flags.steps)


if __name__ == "__main__":
    main()
