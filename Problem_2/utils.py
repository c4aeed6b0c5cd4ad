"""Input/output utilities for Problem 2 (given code: nothing to fill in here).

Images are decoded to RGB uint8 tensors, resized to IMG_SIZE x IMG_SIZE and normalised to
[-1, 1] (x / 127.5 - 1), the input range of Inception-v3.

`image_generator.flow_from_directory(...)` reads a folder of class sub-folders, with the
arguments and batches of the ImageDataGenerator in TensorFlow's guide that the handout points
to (Keras 3 has no ImageDataGenerator). It is a keras.utils.PyDataset, so model.predict /
evaluate / fit take it; each batch's images are decoded in parallel.

The rest is the scripts' plumbing: their one-line endings (script_errors), retrain.py's
Inception-v3, bottleneck cache, TensorBoard logs and saved model, detect.py's sub-models.
"""
import contextlib
import functools
import json
import math
import os
import re
import sys

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")  # before TensorFlow is imported: quiet start-up
# TF 2.21 also prints oneDNN / CPU-feature notices while it loads, whatever the log level
# (TF_ENABLE_ONEDNN_OPTS=0 would hide them, but oneDNN makes convolutions 1.3-1.9x faster
# on x86 CPUs): hide stderr for the import alone; an import error still raises as usual.
_stderr = os.dup(2)
with open(os.devnull, "w") as _null:
    os.dup2(_null.fileno(), 2)
    try:
        import tensorflow as tf
    finally:
        os.dup2(_stderr, 2)
        os.close(_stderr)

import keras  # noqa: E402
import numpy as np  # noqa: E402

from arguments import WEIGHTS_FILE  # noqa: E402

IMG_SIZE = 299
LABELS = ["cat", "dog", "neg"]
# The handout's paths (this one, datasets/..., ../plots) are relative to the Problem_2 folder:
# the scripts' main() functions run there (in_folder), so they work from any folder.
MODEL_PATH = os.path.join("trained_models", "trained.keras")
DATA_HINT = ("The course's images come in P4_cats_and_dogs.zip (the handout's data link): "
             "unzip it and put its datasets folder in Problem_2, so that Problem_2/datasets/ "
             "holds train/, test/ and catswithdogs/.")
# The image formats TensorFlow decodes. Anything that is not an RGB JPEG is converted to
# RGB, so that a stray PNG or greyscale file still fits the model, with a warning that names it.
IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp", ".gif")


class InputError(Exception):
    """A problem with what the user gave (a path, a folder, a file): the message says what to do."""


def warn(message):
    print(f"Warning: {message}", file=sys.stderr)


def maybe_makedirs(path_to_create):
    """Create a directory (and its parents) unless it exists already."""
    os.makedirs(path_to_create, exist_ok=True)


def check_image_file(file_path):
    """Raise InputError unless file_path is an image TensorFlow can decode.

    Returns None for an RGB JPEG, else a short description of what gets converted
    (e.g. "PNG, RGBA" or "JPEG, CMYK").
    """
    from PIL import Image, UnidentifiedImageError

    if os.path.isdir(file_path):
        raise InputError(f"{file_path} is a folder, not an image: pass one image file, e.g. "
                         "--image datasets/catswithdogs/<name>.jpg")
    if not os.path.isfile(file_path):
        raise InputError(f"image not found: {file_path}")
    try:
        with Image.open(file_path) as img:
            fmt, mode = img.format, img.mode
    except (UnidentifiedImageError, OSError) as exc:
        raise InputError(f"{file_path} is not a readable image ({exc})") from None
    try:  # decode it all (JPEGs at 1/8 scale: fast), so a truncated file fails here, clearly
        with Image.open(file_path) as img:
            if fmt in ("JPEG", "MPO"):
                img.draft("RGB", (max(1, img.width // 8), max(1, img.height // 8)))
            img.load()
    except (OSError, SyntaxError, ValueError) as exc:
        raise InputError(f"{file_path} is truncated or corrupt ({exc}): copy or download it "
                         "again, or delete it") from None
    if fmt == "MPO":  # multi-picture JPEG (some cameras): TensorFlow reads its first image
        fmt = "JPEG"
    if fmt not in {"JPEG", "PNG", "BMP", "GIF"}:
        raise InputError(f"{file_path}: {fmt} images are not supported; convert it to JPEG")
    if fmt == "JPEG" and mode == "RGB":
        return None
    return f"{fmt}, {mode}"


def decode_image_bytes(contents):
    """Graph-friendly decoding: JPEG, PNG, BMP or GIF bytes to an RGB uint8 [H, W, 3] tensor.
    Grayscale is repeated to 3 channels, alpha dropped, CMYK converted."""
    image = tf.io.decode_image(contents, channels=3, expand_animations=False)
    image.set_shape([None, None, 3])
    return image


def decode_jpeg(file_path):
    """Read an image file as an RGB uint8 tensor of shape [H, W, 3].

    Images that are not RGB JPEGs (PNG, grayscale, RGBA, CMYK, ...) are converted to RGB
    with a warning; a missing or unreadable file raises InputError.
    """
    converted = check_image_file(file_path)
    if converted:
        warn(f"{file_path} is not an RGB JPEG ({converted}): converted to RGB")
    try:
        return decode_image_bytes(tf.io.read_file(file_path))
    except tf.errors.OpError as exc:
        raise InputError(f"could not decode {file_path}: {tf_error_text(exc)}") from None


def tf_error_text(exc):
    """The readable part of a TensorFlow op error, without its op and node dump."""
    import re

    text = re.sub(r"\{\{[^}]*\}\}|\[\[[^\]]*\]\]|\[Op:[^\]]*\].*", "", exc.message)
    text = re.sub(r"^.*?transformation with iterator: [\w:]+: ", "", text, flags=re.S)
    return " ".join(text.split()) or type(exc).__name__


def normalize_image(image):
    """Pixel values [0, 255] -> [-1, 1] (float32)."""
    image = tf.cast(image, tf.float32)
    return (image / 127.5) - 1


def resize_image(image, img_size):
    """Bilinear resize of an [H, W, C] (or [N, H, W, C]) image to img_size x img_size."""
    return tf.image.resize(image, (img_size, img_size))


def normalize_resize_image(image, img_size=IMG_SIZE):
    return resize_image(normalize_image(image), img_size)


def load_trained_model(path=MODEL_PATH):
    """The full model saved by retrain.py (Inception-v3, classifier, softmax)."""
    if not os.path.isfile(path):
        raise InputError(f"no trained model at {path}: run retrain.py first "
                         "(python retrain.py --image_dir datasets/train)")
    note = untrained_note(path)
    if note:
        warn(note)
    return keras.models.load_model(path)


def model_info_path(model_path=MODEL_PATH):
    """trained_models/trained.json: written beside the model by retrain.py, it says what the
    model was trained from, e.g. an untrained backbone (--weights none), so that every
    result made with the model can say so."""
    return os.path.splitext(model_path)[0] + ".json"


def read_model_info(model_path=MODEL_PATH):
    """What retrain.py wrote beside the model (a dict; empty if there is nothing)."""
    try:
        with open(model_info_path(model_path)) as f:
            return json.load(f)
    except (OSError, ValueError):
        return {}


def untrained_note(model_path=MODEL_PATH):
    """A one-line warning if the model was retrained on an untrained backbone, else None."""
    if not read_model_info(model_path).get("untrained_backbone"):
        return None
    weights = read_model_info(model_path).get("weights", "none")
    return (f"UNTRAINED BACKBONE (retrain.py --weights {weights}): random features, results near "
            "chance -- a smoke run, not a result")


def _list_class_images(directory, classes):
    """Image paths and class indices under directory/<class>/, sorted by name per class."""
    if not os.path.isdir(directory):
        raise InputError(f"image folder not found: {directory}")
    filenames, labels, skipped, converted = [], [], [], []
    for index, name in enumerate(classes):
        class_dir = os.path.join(directory, name)
        if not os.path.isdir(class_dir):
            raise InputError(f"class folder not found: {class_dir} (expected one sub-folder "
                             f"per class in {directory}: {', '.join(classes)})")
        found = 0
        for root, dirs, files in os.walk(class_dir, followlinks=True):
            dirs.sort()
            for fname in sorted(files):
                relative = os.path.relpath(os.path.join(root, fname), directory)
                if fname.startswith("."):
                    continue  # .DS_Store and other hidden files
                if not fname.lower().endswith(IMAGE_EXTENSIONS):
                    skipped.append(relative)
                    continue
                kind = check_image_file(os.path.join(directory, relative))
                if kind:
                    converted.append(f"{relative} ({kind})")
                filenames.append(relative)
                labels.append(index)
                found += 1
        if found == 0:
            raise InputError(f"class folder {class_dir} holds no images "
                             f"({', '.join(IMAGE_EXTENSIONS)})")
    if skipped:
        warn(f"ignored {len(skipped)} file(s) that are not {'/'.join(IMAGE_EXTENSIONS)} "
             f"images: {_some(skipped)}")
    if converted:
        warn(f"{len(converted)} image(s) are not RGB JPEGs and are converted to RGB: "
             f"{_some(converted)}")
    return filenames, labels


def _some(items, n=5):
    shown = ", ".join(items[:n])
    return shown + (f" and {len(items) - n} more" if len(items) > n else "")


def check_image_folder(directory, option="--image_dir", suggest="train"):
    """Raise InputError unless directory holds the class sub-folders cat/, dog/, neg/ with
    readable images in each; the message says what to pass instead (option: the command-line
    flag; suggest: the sub-folder to propose when directory is datasets/ itself).

    Needs no network: the scripts call it before building or loading a model. Returns
    (filenames relative to directory, class indices), in flow_from_directory's order.
    """
    classes = ", ".join(f"{c}/" for c in LABELS)
    if not os.path.exists(directory):
        parts = os.path.normpath(os.path.abspath(directory)).split(os.sep)
        if "datasets" in parts:  # is the course's datasets/ folder itself missing?
            datasets = os.sep.join(parts[:parts.index("datasets") + 1])
            if not os.path.isdir(datasets):
                raise InputError(f"image folder not found: {directory}. {DATA_HINT}")
        raise InputError(f"image folder not found: {directory} (pass {option} a folder with "
                         f"the class sub-folders {classes})")
    if not os.path.isdir(directory):
        raise InputError(f"{directory} is a file, not a folder: pass {option} a folder with "
                         f"the class sub-folders {classes}")
    if not any(os.path.isdir(os.path.join(directory, c)) for c in LABELS):
        path = os.path.normpath(directory)
        name, parent = os.path.basename(path), os.path.dirname(path) or "."
        if name in LABELS:
            raise InputError(f"{directory} is the class folder {name}/ itself: pass the folder "
                             f"that holds {classes}: {option} {parent}")
        subdirs = sorted(d for d in os.listdir(directory)
                         if os.path.isdir(os.path.join(directory, d)) and not d.startswith("."))
        usable = [d for d in subdirs
                  if all(os.path.isdir(os.path.join(directory, d, c)) for c in LABELS)]
        if usable:
            pick = suggest if suggest in usable else usable[0]
            raise InputError(f"{directory} holds {', '.join(d + '/' for d in subdirs)}, not the "
                             f"class folders {classes}: pass {option} {os.path.join(directory, pick)}")
    import io

    with contextlib.redirect_stderr(io.StringIO()):  # flow_from_directory warns later
        return _list_class_images(directory, LABELS)


@contextlib.contextmanager
def in_folder(folder):
    """Run the block with folder as the working directory, then go back."""
    previous = os.getcwd()
    os.chdir(folder)
    try:
        yield
    finally:
        os.chdir(previous)


class DirectoryIterator(keras.utils.PyDataset):
    """Batches (images, one-hot labels) of a folder of class sub-folders, as numpy arrays.

    The guide's DirectoryIterator API: `next(it)` (or `it.next()`) gives the next
    batch and starts over (reshuffled if shuffle) after the last one; `len(it)` is the
    number of batches; `it[i]` is batch i; model.predict(it), model.evaluate(it) and
    model.fit(it) take it (a keras.utils.PyDataset). `samples`, `filenames` (relative to
    the folder, in order; shuffling changes only the batches' order), `filepaths`,
    `classes` (the label index of each file), `class_indices`, `batch_size`, `shuffle`
    and `index_array` (the image order of the current pass) describe it. `for batch in it:`
    makes one pass and stops, so that a loop over it ends; next(it) never runs out.
    """

    def __init__(self, directory, image_data_generator, target_size=(256, 256), classes=None,
                 class_mode="categorical", batch_size=32, shuffle=True, seed=None,
                 interpolation="nearest"):
        super().__init__()
        if classes is None:
            classes = sorted(d for d in os.listdir(directory)
                             if os.path.isdir(os.path.join(directory, d))) \
                if os.path.isdir(directory) else []
        if class_mode not in {"categorical", None}:
            raise ValueError("class_mode must be 'categorical' or None")
        self.directory = directory
        self.image_data_generator = image_data_generator
        self.class_mode = class_mode
        self.class_indices = {name: i for i, name in enumerate(classes)}
        self.num_classes = len(classes)
        self.filenames, labels = _list_class_images(directory, classes)
        self.filepaths = [os.path.join(directory, f) for f in self.filenames]
        self.classes = np.array(labels, dtype=np.int32)
        self.labels = self.classes
        self.samples = self.n = len(self.filenames)
        self.batch_size = batch_size
        self.shuffle = shuffle
        self.seed = seed
        self.target_size = tuple(target_size)
        self.image_shape = self.target_size + (3,)
        self.interpolation = interpolation
        self.batch_index = 0
        self.total_batches_seen = 0
        self._rng = np.random.default_rng(seed)
        self._set_index_array()

    def _set_index_array(self):
        self.index_array = (self._rng.permutation(self.samples) if self.shuffle
                            else np.arange(self.samples))

    def __len__(self):
        return math.ceil(self.samples / self.batch_size)

    def __getitem__(self, idx):
        if not -len(self) <= idx < len(self):
            raise IndexError(f"batch {idx} asked for, but the iterator has {len(self)} "
                             f"batches of {self.batch_size} images")
        return self._load(self._batch_indices(idx % len(self)))

    def __next__(self):
        batch = self._load(self._batch_indices(self.batch_index))
        self.batch_index += 1
        self.total_batches_seen += 1
        if self.batch_index == len(self):  # a full pass: start over, so next(it) never runs out
            self.reset()
            self._set_index_array()
        return batch

    def _batch_indices(self, idx):
        return self.index_array[idx * self.batch_size:(idx + 1) * self.batch_size]

    def next(self):
        """The same as next(it), under the guide's method name."""
        return self.__next__()

    def reset(self):
        self.batch_index = 0

    def on_epoch_end(self):
        """Called by model.fit after each epoch: a new order when shuffling."""
        if self.shuffle:
            self._set_index_array()

    def _load(self, indices):
        """Decode, resize and preprocess the images of indices (in parallel, with tf.data)."""
        preprocess = self.image_data_generator.preprocessing_function
        size, method = self.target_size, self.interpolation

        def load(path):
            image = decode_image_bytes(tf.io.read_file(path))
            image = tf.image.resize(image, size, method=method)
            return preprocess(image) if preprocess is not None else image

        paths = tf.constant([self.filepaths[i] for i in indices])
        ds = tf.data.Dataset.from_tensor_slices(paths).map(
            load, num_parallel_calls=tf.data.AUTOTUNE, deterministic=True).batch(len(indices))
        try:
            images = np.asarray(ds.get_single_element(), np.float32)
        except tf.errors.OpError:
            self._raise_unreadable(indices)
            raise
        if self.class_mode is None:
            return images
        return images, np.eye(self.num_classes, dtype=np.float32)[self.classes[indices]]

    def _raise_unreadable(self, indices):
        """Find the file that failed to decode and say which (tf.data's error does not)."""
        for i in indices:
            try:
                decode_image_bytes(tf.io.read_file(self.filepaths[i]))
            except tf.errors.OpError as exc:
                raise InputError(f"could not decode {self.filepaths[i]}: "
                                 f"{tf_error_text(exc)}") from None


class ImageDataGenerator:
    """The part of the guide's ImageDataGenerator this homework uses: a preprocessing
    function applied to every resized image, and flow_from_directory."""

    def __init__(self, preprocessing_function=None):
        self.preprocessing_function = preprocessing_function

    def flow_from_directory(self, directory, target_size=(256, 256), classes=None,
                            class_mode="categorical", batch_size=32, shuffle=True, seed=None,
                            interpolation="nearest"):
        """Iterate over directory/<class>/<image> (classes: sub-folder names, in label
        order; default: all sub-folders, sorted)."""
        iterator = DirectoryIterator(directory, self, target_size, classes, class_mode,
                                     batch_size, shuffle, seed, interpolation)
        print(f"Found {iterator.samples} images belonging to {iterator.num_classes} classes.")
        return iterator


image_generator = ImageDataGenerator(preprocessing_function=normalize_image)


# ---- the scripts' ending: one line for a bad argument or a part still to do ------------------

# The message of a part still to do (the starter kit raises it), e.g.
# "Problem 2 (i): implement get_bottleneck_dataset".
STUB_RE = re.compile(r"Problem 2 \((?:i|ii|iii|vi|vii|x|xii)\): implement [\w.]+")


@contextlib.contextmanager
def script_errors(script):
    """Around a script's work in main(): an InputError (a bad path or file) or a part still to
    do (the starter's NotImplementedError) ends the script with one line, not a traceback.
    Any other NotImplementedError (TensorFlow's own) keeps its traceback: file and line."""
    try:
        yield
    except InputError as exc:
        sys.exit(f"error: {exc}")
    except NotImplementedError as exc:
        stub = STUB_RE.search(str(exc))
        if stub is None:
            raise
        sys.exit(f"{script}: {stub.group(0)} (fill in its region in {script})")


# ---- retrain.py: Inception-v3, the bottleneck cache, TensorBoard, the saved model -------------

IMG_SHAPE = (IMG_SIZE, IMG_SIZE, 3)
WEIGHTS_URL = ("https://storage.googleapis.com/tensorflow/keras-applications/inception_v3/"
               + WEIGHTS_FILE)
# Bottleneck vectors of earlier runs, keyed by each image file's content and the base model's
# weights (as TensorFlow Hub's retrain.py kept them): a second run skips the extraction.
BOTTLENECK_DIR = "bottlenecks"


STAND_IN = "stand-in"  # --weights stand-in: stand_in_base_model


def create_base_model(weights="imagenet"):
    """Inception-v3 without its top layer, average-pooled: a 2048-vector per image.

    weights: "imagenet" (downloaded once, then cached in ~/.keras/models/), the path of a
    local weights file, None for an untrained backbone (smoke runs only), or STAND_IN for
    stand_in_base_model (a pipeline check in seconds).
    """
    import socket

    if weights == STAND_IN:
        return stand_in_base_model()
    if weights not in ("imagenet", None) and not os.path.isfile(weights):
        raise InputError(f"weights file not found: {weights}")
    if weights is None:  # the same random backbone every run (and so its cached bottlenecks)
        keras.utils.set_random_seed(0)
    old_timeout = socket.getdefaulttimeout()
    socket.setdefaulttimeout(60)  # a dead network fails the download instead of hanging
    try:
        model = keras.applications.InceptionV3(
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
    if weights is None:
        warn("untrained Inception-v3 backbone (--weights none): its features are random, so "
             "the classifier's accuracy will be near chance (about 33%). Smoke run only.")
    return model


def stand_in_base_model():
    """A small untrained CNN with Inception-v3's interface where the scripts rely on it: a
    299 x 299 x 3 input, a last convolution "mixed10" of 8 x 8 x 2048 (detect.py's K x K
    regions, layers[-2]) and its average pooling last (the 2048-vector bottleneck). It checks
    that retrain.py, classify.py and detect.py work together in seconds rather than minutes;
    its features are random (accuracy near chance)."""
    keras.utils.set_random_seed(0)  # the same stand-in every run (and so its cached bottlenecks)
    layers = keras.layers
    images = keras.Input(shape=IMG_SHAPE)
    x = layers.Conv2D(8, 3, strides=4, activation="tanh")(images)                # 299 -> 75
    x = layers.Conv2D(16, 3, strides=3, activation="tanh")(x)                    # 75 -> 25
    x = layers.Conv2D(2048, 3, strides=3, activation="tanh", name="mixed10")(x)  # 25 -> 8
    model = keras.Model(images, layers.GlobalAveragePooling2D(name="avg_pool")(x),
                        name="stand_in_inception_v3")
    warn("stand-in backbone (--weights stand-in): a small random CNN with Inception-v3's "
         "interface; results near chance. A check that the scripts work together, not a result.")
    return model


def file_digest(path):
    import hashlib

    with open(path, "rb") as f:
        return hashlib.sha1(f.read()).hexdigest()


def bottleneck_cache_key(model, img_size, extract=None):
    """A fingerprint of what the bottleneck vectors depend on besides the images: the base
    model's weights, the image size and the code of extract (get_bottleneck_dataset)."""
    import hashlib
    import inspect

    key = hashlib.sha1(f"{model.name} {img_size}".encode())
    for w in model.get_weights():
        key.update(str(w.shape).encode())
        key.update(np.ascontiguousarray(w).tobytes())
    try:
        key.update(inspect.getsource(extract).encode())
    except (OSError, TypeError):
        pass
    return key.hexdigest()[:16]


def cached_bottlenecks(extract, model, image_dir, img_size, cache_dir=BOTTLENECK_DIR):
    """extract(model, img_dir=image_dir, img_size=img_size) (retrain.py's get_bottleneck_dataset),
    from the cache where every image of image_dir is in it: cache_dir/<key>.npz maps each image
    file's SHA-1 to its vector, one file per bottleneck_cache_key. A changed image, base model
    or extract computes them again. Returns (data set, number of images), as extract does."""
    try:
        filenames, labels = check_image_folder(image_dir)
    except InputError:  # extract says what is wrong
        return extract(model, img_dir=image_dir, img_size=img_size)
    digests = [file_digest(os.path.join(image_dir, f)) for f in filenames]
    cache_file = os.path.join(cache_dir, bottleneck_cache_key(model, img_size, extract) + ".npz")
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
    dataset, count = extract(model, img_dir=image_dir, img_size=img_size)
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


def fit_logged(model, loss, metric, train_batches, steps, lr, log_dir):
    """Compile model with SGD(lr) and train it for steps batches (one epoch), logging loss and
    accuracy per batch to log_dir: Keras's running means over the epoch (run "train") and each
    batch's own values (run "train_per_batch"; train_batches must then be batches of one size)."""
    model.compile(optimizer=keras.optimizers.SGD(learning_rate=lr), loss=loss, metrics=[metric])
    model.summary()
    tensorboard_callback = keras.callbacks.TensorBoard(log_dir=log_dir, update_freq="batch")
    per_batch = PerBatchScalars(os.path.join(log_dir, "train_per_batch"))
    model.fit(train_batches, epochs=1, steps_per_epoch=steps,
              callbacks=[tensorboard_callback, per_batch], shuffle=False, verbose=2)


def write_graph(model, log_dir="retrain_logs"):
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


SUMMARY_FILE = "base_model_summary.txt"


def summarize_base_model(model, log_dir="retrain_logs", last=2):
    """model.summary() in full to log_dir/base_model_summary.txt (Inception-v3: some 900 lines)
    and, printed, its header, its `last` layers (for Inception-v3: the last convolution block,
    mixed10, and the pooling that turns it into the bottleneck vector) and its parameter counts."""
    lines = []
    old_columns = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "160"  # wide enough for every column, terminal or not
    try:
        model.summary(print_fn=lambda text, line_break=True: lines.extend(text.splitlines()))
    finally:
        if old_columns is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old_columns
    os.makedirs(log_dir, exist_ok=True)
    path = os.path.join(log_dir, SUMMARY_FILE)
    with open(path, "w", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")
    rows = [ln for ln in lines if ln.strip(" \u2502")]  # no rows of empty cells
    seps = [i for i, ln in enumerate(rows) if ln.startswith(("\u251c", "\u2521"))]  # between layers
    foot = next((i for i, ln in enumerate(rows) if ln.startswith("\u2514")), len(rows) - 1)
    cut = seps[-last] if len(seps) >= last else 0
    head = rows[:next((i for i, ln in enumerate(rows) if ln.startswith("\u2521")), 0) + 1]
    print("\n".join(head + [f"  ... (all {len(seps) + 1} layers: {path})"] + rows[cut + 1:foot + 1]
                    + rows[foot + 1:]))


class _Rehearsed(Exception):
    """The rehearsal of retrain() reached its end."""


def _hint(exc):
    """The Keras 3 hint of tests/kitcore.py (shipped beside Problem_2) for exc, if any."""
    import importlib.util

    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests", "kitcore.py")
    if not os.path.isfile(path):
        return None
    spec = importlib.util.spec_from_file_location("_p2_kitcore", path)
    hints = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(hints)
        return hints.hint_for(hints.error_chain(exc))
    except Exception:  # the hint is a courtesy: never in the way of the error itself
        return None


def _frame_in(exc, filename):
    """'retrain.py, line N: code' of the innermost frame of exc in filename, or None."""
    import traceback

    frames = [f for f in traceback.extract_tb(exc.__traceback__)
              if os.path.abspath(f.filename) == os.path.abspath(filename)]
    return f"{os.path.basename(filename)}, line {frames[-1].lineno}: {frames[-1].line}" if frames else None


@contextlib.contextmanager
def parts_rehearsed(namespace):
    """Around retrain.py's call of retrain(): once it has built the base model, retrain() first
    runs on a stand-in bottleneck set (one zero vector per label), without training and saving
    nothing, and the full model it builds classifies one blank image. Parts (ii) and (iii) so
    run in seconds, and a mistake there ends the script naming its part, before the bottleneck
    extraction and the training (minutes). The base model is built once, for both runs.

    namespace: retrain.py's globals() (what retrain() looks its helpers up in)."""
    real_create = namespace["create_base_model"]

    def create_then_rehearse(weights="imagenet"):
        base = real_create(weights)
        _rehearse(namespace, base, weights)
        return base

    namespace["create_base_model"] = create_then_rehearse
    try:
        yield
    finally:
        namespace["create_base_model"] = real_create


def _rehearse(namespace, base, weights):
    import io

    n = len(LABELS)
    size = base.output.shape[-1]
    x, y = np.zeros((n, size), np.float32), np.eye(n, dtype=np.float32)
    stand_in = tf.data.Dataset.from_tensor_slices((x, y))
    part = ["Problem 2 (ii)"]

    def fit(retrain_model, loss, metric, train_batches, steps):
        retrain_model.compile(optimizer=keras.optimizers.SGD(learning_rate=0.0), loss=loss, metrics=[metric])
        retrain_model.train_on_batch(x, y)  # the loss and metric fit what the model outputs
        part[0] = "Problem 2 (iii)"

    def check_full_model(model, log_dir=None):
        out = model(np.zeros((1, *IMG_SHAPE), np.float32), training=False)
        shape = tuple(getattr(out, "shape", ()))
        if shape != (1, n):
            raise ValueError(f"the full model gives an output of shape {shape} for one image, "
                             f"not (1, {n}): one score per label of {LABELS}")
        raise _Rehearsed

    patches = {"create_base_model": lambda weights=None: base,
               "cached_bottleneck_dataset": lambda *args, **kwargs: (stand_in, n),
               "fit_classifier": fit, "write_graph": check_full_model}
    saved = {k: namespace[k] for k in patches}
    namespace.update(patches)
    try:  # what retrain() prints here would read as if it extracted and trained: kept out
        with contextlib.redirect_stdout(io.StringIO()):
            namespace["retrain"]("", weights=weights, steps=1)
    except _Rehearsed:
        return
    except NotImplementedError as exc:
        if STUB_RE.search(str(exc)):
            return  # a part still to do: the real run names the first one, in the handout's order
        _rehearsal_failed(exc, part[0], namespace)
    except Exception as exc:
        _rehearsal_failed(exc, part[0], namespace)
    finally:
        namespace.update(saved)


def _rehearsal_failed(exc, part, namespace):
    out = [f"retrain.py: {part} failed on a stand-in bottleneck set (checked before the bottleneck "
           "extraction and the training):",
           f"    {type(exc).__name__}: {str(exc).strip()}"]
    where = _frame_in(exc, namespace.get("__file__", ""))
    if where:
        out.append(f"  at {where}")
    hint = _hint(exc)
    if hint:
        out.append(f"  {hint}")
    raise SystemExit("\n".join(out)) from None


def save_full_model(model, weights, image_dir, steps, log_dir="retrain_logs", path=MODEL_PATH):
    """Save the full model to path and, beside it, what it was trained from (model_info_path:
    classify.py and detect.py read it, see untrained_note)."""
    maybe_makedirs(os.path.dirname(path))
    info_path = model_info_path(path)
    if os.path.exists(info_path):
        os.remove(info_path)  # never an old run's facts beside a new model
    model.save(path)
    with open(info_path, "w") as f:
        json.dump({"weights": "none" if weights is None else weights,
                   "untrained_backbone": weights in (None, STAND_IN),
                   "image_dir": os.path.abspath(image_dir), "steps": steps}, f, indent=1)
    if weights in (None, STAND_IN):
        warn("model retrained on an untrained backbone: expect accuracy near chance")
    print(f"Saved the full model to {os.path.abspath(path)}; TensorBoard logs in "
          f"{os.path.abspath(log_dir)}")


# ---- detect.py: the parts of the trained model it runs ----------------------------------------

@functools.lru_cache(maxsize=4)
def get_conv_model(model):
    """model.layers[0] (the base model) up to its layers[-2], the last convolution.
    Built once per model, so that repeated calls reuse its compiled predict function."""
    base_model = model.layers[0]
    return keras.Model(base_model.inputs, base_model.layers[-2].output)


def get_logits_model(model):
    """A function from network inputs [batch, IMG_SIZE, IMG_SIZE, 3] to the pre-softmax class
    scores [batch, 3] of the "classifier" Dense layer, wherever the softmax of model sits."""
    base_model = model.layers[0]
    classifier = _find_layer(model, "classifier")

    def logits_model(images):
        scores = tf.matmul(base_model(images), classifier.kernel)
        return scores + classifier.bias if classifier.use_bias else scores

    return logits_model


def _find_layer(model, name):
    for layer in model.layers:
        if layer.name == name:
            return layer
        if isinstance(layer, keras.Model) and layer is not model.layers[0]:
            try:
                return _find_layer(layer, name)
            except InputError:
                pass
    raise InputError(f'the model has no layer named "{name}": retrain.py must name its '
                     f'Dense layer "{name}"')
