"""Problem 2 (i)-(iii): retrain a linear classifier on top of a pre-trained Inception-v3.

    python retrain.py --image_dir datasets/train
    tensorboard --logdir=retrain_logs        # then open http://127.0.0.1:6006

Writes the full model to trained_models/trained.keras (classify.py and detect.py load it)
and TensorBoard logs to retrain_logs/: loss and accuracy per batch (run "train": Keras's
running means over the epoch; run "train_per_batch": each batch's own values) and the op
graph of the full model (run "graph", GRAPHS tab). Keeps the bottleneck vectors in
bottlenecks/, so that a second run with the same images and weights skips their extraction.
These paths are relative to this script's folder, wherever it is run from.

Inception-v3's ImageNet weights are downloaded (about 90 MB) on the first run. Offline:
    --weights path/to/inception_v3_weights_tf_dim_ordering_tf_kernels_notop.h5
or, for a smoke run only (random features, accuracy near chance): --weights none
"""
import argparse
import hashlib
import inspect
import json
import os
import socket
import sys

import utils  # noqa: E402,F401  (first: it loads TensorFlow without its start-up notices)

import keras  # noqa: E402
import numpy as np  # noqa: E402
import tensorflow as tf  # noqa: E402

from utils import (IMG_SIZE, LABELS, MODEL_PATH, InputError, check_image_folder,  # noqa: E402
                   image_generator, in_folder, maybe_makedirs, model_info_path, warn)

BATCH_SIZE = 100
IMG_SHAPE = (IMG_SIZE, IMG_SIZE, 3)
lr = 0.01
LOG_DIR = "retrain_logs"
STEPS = 5000  # training steps (batches of BATCH_SIZE bottleneck vectors)
BOTTLENECK_BATCH_SIZE = 32  # images per forward pass of Inception-v3
# Bottleneck vectors of earlier runs, keyed by each image file's content and the base model's
# weights (as TensorFlow Hub's retrain.py kept them): a second run skips the extraction.
BOTTLENECK_DIR = "bottlenecks"
PROBLEM_DIR = os.path.dirname(os.path.abspath(__file__))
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
    if weights is None:  # the same random backbone every run (and so its cached bottlenecks)
        keras.utils.set_random_seed(0)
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


def file_digest(path):
    with open(path, "rb") as f:
        return hashlib.sha1(f.read()).hexdigest()


def bottleneck_cache_key(model, img_size):
    """A fingerprint of what the bottleneck vectors depend on besides the images: the base
    model's weights, the image size and the code of get_bottleneck_dataset."""
    key = hashlib.sha1(f"{model.name} {img_size}".encode())
    for w in model.get_weights():
        key.update(str(w.shape).encode())
        key.update(np.ascontiguousarray(w).tobytes())
    try:
        key.update(inspect.getsource(get_bottleneck_dataset).encode())
    except (OSError, TypeError):
        pass
    return key.hexdigest()[:16]


def cached_bottleneck_dataset(model, image_dir, img_size, cache_dir=BOTTLENECK_DIR):
    """get_bottleneck_dataset(model, image_dir, img_size), from the cache where every image
    of image_dir is in it: cache_dir/<key>.npz maps each image file's SHA-1 to its vector,
    one file per bottleneck_cache_key. A changed image or base model computes them again."""
    try:
        filenames, labels = check_image_folder(image_dir)
    except InputError:  # get_bottleneck_dataset says what is wrong
        return get_bottleneck_dataset(model, img_dir=image_dir, img_size=img_size)
    digests = [file_digest(os.path.join(image_dir, f)) for f in filenames]
    cache_file = os.path.join(cache_dir, bottleneck_cache_key(model, img_size) + ".npz")
    cache = {}
    if os.path.isfile(cache_file):
        try:
            with np.load(cache_file) as f:
                cache = dict(zip(f["digests"].tolist(), f["vectors"]))
        except (OSError, ValueError, KeyError):
            warn(f"ignored an unreadable bottleneck cache {cache_file}")
    missing = sum(d not in cache for d in digests)
    if not missing:
        print(f"Found {len(digests)} images; their bottleneck vectors are cached in "
              f"{os.path.abspath(cache_file)} (delete that file to compute them again)")
        x = np.stack([cache[d] for d in digests]).astype(np.float32)
        y = np.eye(len(LABELS), dtype=np.float32)[labels]
        return tf.data.Dataset.from_tensor_slices((x, y)), len(digests)

    if cache:
        print(f"{missing} of {len(digests)} images are new or changed since the cached run")
    dataset, count = get_bottleneck_dataset(model, img_dir=image_dir, img_size=img_size)
    try:
        pairs = list(dataset.as_numpy_iterator())
        x = np.stack([np.reshape(v, -1) for v, _ in pairs]).astype(np.float32)
        y = np.stack([np.reshape(t, -1) for _, t in pairs])
    except Exception:  # an unusual data set: train on it, cache nothing
        return dataset, count
    if len(x) != len(digests) or not np.array_equal(np.argmax(y, 1), labels):
        warn("bottleneck vectors not cached: get_bottleneck_dataset gave "
             f"{len(x)} vectors for {len(digests)} images, or labels out of order")
        return dataset, count
    cache.update(zip(digests, x))
    maybe_makedirs(cache_dir)
    partial = cache_file + ".part.npz"
    np.savez(partial, digests=np.array(list(cache)), vectors=np.stack(list(cache.values())))
    os.replace(partial, cache_file)  # never a half-written cache
    return dataset, count


class PerBatchScalars(keras.callbacks.Callback):
    """Logs each batch's own loss and metrics to TensorBoard (run "train_per_batch", the same
    tags as Keras's "train" run). Keras's per-batch values are running means over the epoch;
    with equal batch sizes the k-th batch's own value is k * mean_k - (k - 1) * mean_(k-1)."""

    def __init__(self, log_dir):
        super().__init__()
        self.writer = tf.summary.create_file_writer(log_dir)
        self.step, self.means = 0, {}

    def on_epoch_begin(self, epoch, logs=None):
        self.means = {}

    def on_train_batch_end(self, batch, logs=None):
        self.step += 1
        k = batch + 1
        with self.writer.as_default(step=self.step):
            for name, mean in (logs or {}).items():
                mean = float(mean)
                tf.summary.scalar("batch_" + name, k * mean - (k - 1) * self.means.get(name, 0.0))
                self.means[name] = mean

    def on_train_end(self, logs=None):
        self.writer.close()


def fit_classifier(retrain_model, loss, metric, train_batches, steps):
    """Train retrain_model with SGD(lr), logging loss and accuracy per batch to LOG_DIR:
    Keras's running means over the epoch (run "train") and each batch's own values (run
    "train_per_batch"; train_batches must then be batches of one size)."""
    retrain_model.compile(optimizer=keras.optimizers.SGD(learning_rate=lr), loss=loss,
                          metrics=[metric])
    retrain_model.summary()
    tensorboard_callback = keras.callbacks.TensorBoard(log_dir=LOG_DIR, update_freq="batch")
    per_batch = PerBatchScalars(os.path.join(LOG_DIR, "train_per_batch"))
    retrain_model.fit(train_batches, epochs=1, steps_per_epoch=steps,
                      callbacks=[tensorboard_callback, per_batch], shuffle=False, verbose=2)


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
    # TF 2.21's trace_export leaves graph collection on: every later eager op would pile into
    # the next trace (a second write_graph in one process then gives TensorBoard graphs it
    # cannot merge). Turn it off.
    from tensorflow.python.eager import context

    context.context().disable_graph_collection()


def retrain(image_dir, weights="imagenet", steps=STEPS):
    # Create the base model from the pre-trained model InceptionV3
    base_model = create_base_model(weights)
    if weights is None:
        warn("untrained Inception-v3 backbone (--weights none): its features are random, so "
             "the classifier's accuracy will be near chance (about 33%). Smoke run only.")
    base_model.summary()

    print("Generating Bottleneck Dataset... this may take some minutes.")
    bottleneck_train_ds, num_train = cached_bottleneck_dataset(base_model, image_dir, IMG_SIZE)
    # Repeated before batching: every batch holds BATCH_SIZE vectors (see PerBatchScalars).
    train_batches = bottleneck_train_ds.shuffle(10000).repeat().batch(BATCH_SIZE)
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
    info_path = model_info_path(MODEL_PATH)
    if os.path.exists(info_path):
        os.remove(info_path)  # never an old run's facts beside a new model
    model.save(MODEL_PATH)
    with open(info_path, "w") as f:  # classify.py and detect.py read it (utils.untrained_note)
        json.dump({"weights": "none" if weights is None else weights,
                   "untrained_backbone": weights is None,
                   "image_dir": os.path.abspath(image_dir), "steps": steps}, f, indent=1)
    if weights is None:
        warn("model retrained on an untrained backbone: expect accuracy near chance")
    print(f"Saved the full model to {os.path.abspath(MODEL_PATH)}; TensorBoard logs in "
          f"{os.path.abspath(LOG_DIR)}")


def main(argv=None):
    parser = argparse.ArgumentParser(description="Retrain Inception-v3's top layer on cats, "
                                                 "dogs and negatives.")
    parser.add_argument("--image_dir", type=str, default=None,
                        help="folder with one sub-folder per class (default: datasets/train "
                             "in the Problem_2 folder)")
    parser.add_argument("--weights", type=str, default="imagenet",
                        help="'imagenet' (default, downloaded once), the path of a local "
                             f"{WEIGHTS_FILE}, or 'none' (untrained backbone, smoke runs only)")
    parser.add_argument("--steps", type=int, default=STEPS,
                        help="training steps of the classifier (%(default)s)")
    flags = parser.parse_args(argv)
    if flags.steps < 1:
        parser.error("--steps must be at least 1")
    weights = None if flags.weights.lower() == "none" else flags.weights
    if weights not in (None, "imagenet"):
        weights = os.path.abspath(weights)  # user-given paths are relative to the cwd
    # The handout's paths (datasets/train, trained_models/, retrain_logs/, bottlenecks/) are
    # relative to this script's folder, wherever it is run from.
    image_dir = flags.image_dir or os.path.relpath(os.path.join(PROBLEM_DIR, "datasets", "train"))
    try:
        check_image_folder(image_dir, "--image_dir", "train")  # before Inception-v3 is built
        if weights not in (None, "imagenet") and not os.path.isfile(weights):
            raise InputError(f"weights file not found: {flags.weights}")
        image_dir = os.path.abspath(image_dir)  # before changing folders
        with in_folder(PROBLEM_DIR):
            retrain(image_dir, weights=weights, steps=flags.steps)
    except InputError as exc:
        sys.exit(f"error: {exc}")


if __name__ == "__main__":
    main()
