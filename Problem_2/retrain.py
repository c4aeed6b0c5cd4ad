"""Problem 2 (i)-(iii): retrain a linear classifier on top of a pre-trained Inception-v3.

    python retrain.py --image_dir datasets/train
    tensorboard --logdir=retrain_logs        # then open http://127.0.0.1:6006

Writes the full model to trained_models/trained.keras (classify.py and detect.py load it)
and TensorBoard logs to retrain_logs/: per-batch loss and accuracy (run "train") and the
op graph of the full model (run "graph", GRAPHS tab).

Inception-v3's ImageNet weights are downloaded (about 90 MB) on the first run. Offline:
    --weights path/to/inception_v3_weights_tf_dim_ordering_tf_kernels_notop.h5
or, for a smoke run only (random features, accuracy near chance): --weights none
"""
import argparse
import os
import socket
import sys

import keras
import numpy as np
import tensorflow as tf

from utils import (IMG_SIZE, LABELS, MODEL_PATH, UNTRAINED_MARKER, InputError, image_generator,
                   maybe_makedirs, warn)

BATCH_SIZE = 100
IMG_SHAPE = (IMG_SIZE, IMG_SIZE, 3)
lr = 0.01
LOG_DIR = "retrain_logs"
STEPS = 5000  # training steps (batches of BATCH_SIZE bottleneck vectors)
BOTTLENECK_BATCH_SIZE = 32  # images per forward pass of Inception-v3
WEIGHTS_FILE = "inception_v3_weights_tf_dim_ordering_tf_kernels_notop.h5"
WEIGHTS_URL = ("https://storage.googleapis.com/tensorflow/keras-applications/inception_v3/"
               + WEIGHTS_FILE)


def get_bottleneck_dataset(model, img_dir, img_size):
    """Run every image of img_dir/{cat,dog,neg}/ through model (the base network).

    Returns (tf.data.Dataset of (bottleneck vector, one-hot label) pairs, number of images).
    """
    # image_generator works like Keras 2's ImageDataGenerator (see utils.py):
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


def create_base_model(weights="imagenet"):
    """Inception-v3 without its top layer, average-pooled: a 2048-vector per image.

    weights: "imagenet" (downloaded once, then cached in ~/.keras/models/), the path of a
    local weights file, or None for an untrained backbone (smoke runs only).
    """
    if weights not in ("imagenet", None) and not os.path.isfile(weights):
        raise InputError(f"weights file not found: {weights}")
    old_timeout = socket.getdefaulttimeout()
    socket.setdefaulttimeout(60)  # a dead network fails the download instead of hanging
    try:
        return keras.applications.InceptionV3(
            input_shape=IMG_SHAPE, include_top=False, pooling="avg", weights=weights)
    except Exception as exc:
        if weights != "imagenet":
            raise InputError(f"could not load Inception-v3 weights from {weights}: {exc}\n"
                             f"It must be Keras's {WEIGHTS_FILE}.") from None
        raise InputError(
            f"could not download Inception-v3's ImageNet weights:\n    {exc}\n"
            "Options:\n"
            "  1. run again with internet access (Keras keeps the file in ~/.keras/models/);\n"
            f"  2. get {WEIGHTS_URL}\n"
            "     elsewhere and pass it: python retrain.py --image_dir datasets/train "
            f"--weights path/to/{WEIGHTS_FILE}\n"
            "  3. offline smoke run with an untrained backbone (accuracy near chance, for "
            "checking the pipeline only):\n"
            "     python retrain.py --image_dir datasets/train --weights none") from None
    finally:
        socket.setdefaulttimeout(old_timeout)


def fit_classifier(retrain_model, loss, metric, train_batches, steps):
    """Train retrain_model with SGD(lr), logging loss and accuracy per batch to LOG_DIR/train."""
    retrain_model.compile(optimizer=keras.optimizers.SGD(learning_rate=lr), loss=loss,
                          metrics=[metric])
    retrain_model.summary()
    tensorboard_callback = keras.callbacks.TensorBoard(log_dir=LOG_DIR, update_freq="batch")
    retrain_model.fit(train_batches, epochs=1, steps_per_epoch=steps,
                      callbacks=[tensorboard_callback], shuffle=False, verbose=2)


def write_graph(model, log_dir=LOG_DIR):
    """Write the op graph of model to log_dir/graph for TensorBoard's GRAPHS tab.

    Keras 3's TensorBoard callback writes no op graph, so trace one forward pass (tag
    "full_model"), and also write the graph with tensor shapes ("?" = any batch size).
    """
    forward = tf.function(lambda images: model(images, training=False))
    input_spec = tf.TensorSpec((None, *model.layers[0].input.shape[1:]), tf.float32)
    writer = tf.summary.create_file_writer(os.path.join(log_dir, "graph"))
    tf.summary.trace_on(graph=True)
    concrete = forward.get_concrete_function(input_spec)
    concrete(tf.zeros((1, *input_spec.shape[1:])))
    with writer.as_default():
        tf.summary.trace_export(name="full_model", step=0)
        tf.summary.graph(concrete.graph.as_graph_def(add_shapes=True))
    writer.close()


def retrain(image_dir, weights="imagenet", steps=STEPS):
    # Create the base model from the pre-trained model InceptionV3
    base_model = create_base_model(weights)
    if weights is None:
        warn("untrained Inception-v3 backbone (--weights none): its features are random, so "
             "the classifier's accuracy will be near chance (about 33%). Smoke run only.")
    base_model.summary()

    print("Generating Bottleneck Dataset... this may take some minutes.")
    bottleneck_train_ds, num_train = get_bottleneck_dataset(
        base_model, img_dir=image_dir, img_size=IMG_SIZE
    )
    train_batches = bottleneck_train_ds.shuffle(10000).batch(BATCH_SIZE).repeat()
    print(f"Done generating Bottleneck Dataset ({num_train} images)")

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

    # Saved compiled, as the original did: classify.py may call model.evaluate.
    model.compile(optimizer=keras.optimizers.SGD(learning_rate=lr), loss=loss, metrics=[metric])
    write_graph(model, LOG_DIR)
    maybe_makedirs(os.path.dirname(MODEL_PATH))
    model.save(MODEL_PATH)
    if weights is None:
        with open(UNTRAINED_MARKER, "w") as f:
            f.write("This model was retrained with --weights none (untrained backbone).\n")
        warn("model retrained on an untrained backbone: expect accuracy near chance")
    elif os.path.exists(UNTRAINED_MARKER):
        os.remove(UNTRAINED_MARKER)
    print(f"Saved the full model to {MODEL_PATH}; TensorBoard logs in {LOG_DIR}/")


def main(argv=None):
    parser = argparse.ArgumentParser(description="Retrain Inception-v3's top layer on cats, "
                                                 "dogs and negatives.")
    parser.add_argument("--image_dir", type=str, default="datasets/train",
                        help="folder with one sub-folder per class (%(default)s)")
    parser.add_argument("--weights", type=str, default="imagenet",
                        help="'imagenet' (default, downloaded once), the path of a local "
                             f"{WEIGHTS_FILE}, or 'none' (untrained backbone, smoke runs only)")
    parser.add_argument("--steps", type=int, default=STEPS,
                        help="training steps of the classifier (%(default)s)")
    flags = parser.parse_args(argv)
    if flags.steps < 1:
        parser.error("--steps must be at least 1")
    weights = None if flags.weights.lower() == "none" else flags.weights
    if not os.path.isdir(flags.image_dir):  # before the minutes of loading Inception-v3
        sys.exit(f"error: image folder not found: {flags.image_dir} (it must hold one "
                 f"sub-folder per class: {', '.join(LABELS)})")
    try:
        retrain(flags.image_dir, weights=weights, steps=flags.steps)
    except InputError as exc:
        sys.exit(f"error: {exc}")


if __name__ == "__main__":
    main()
