"""Input/output utilities for Problem 2 (given code: nothing to fill in here).

Images are decoded to RGB uint8 tensors, resized to IMG_SIZE x IMG_SIZE and normalised to
[-1, 1] (x / 127.5 - 1), the input range of Inception-v3.

`image_generator.flow_from_directory(...)` reads a folder of class sub-folders, like the
Keras 2 ImageDataGenerator that the original starter code used (Keras 3 removed it). It is
built on tf.data, so images are decoded and resized in parallel with the network's work.
"""
import math
import os
import sys

import numpy as np
import tensorflow as tf

IMG_SIZE = 299
LABELS = ["cat", "dog", "neg"]
MODEL_PATH = os.path.join("trained_models", "trained.keras")
# Written beside the model by `retrain.py --weights none`: the model's features are random.
UNTRAINED_MARKER = os.path.join("trained_models", "UNTRAINED_BACKBONE.txt")
# The image formats TensorFlow decodes. Anything that is not an RGB JPEG is converted to
# RGB with a warning (as Keras 2's flow_from_directory converted them silently).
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

    if not os.path.isfile(file_path):
        raise InputError(f"image not found: {file_path}")
    try:
        with Image.open(file_path) as img:
            fmt, mode = img.format, img.mode
    except (UnidentifiedImageError, OSError) as exc:
        raise InputError(f"{file_path} is not a readable image ({exc})") from None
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
        raise InputError(f"could not decode {file_path}: {exc.message}") from None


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
    import keras

    if not os.path.isfile(path):
        raise InputError(f"no trained model at {path}: run retrain.py first "
                         "(python retrain.py --image_dir datasets/train)")
    if os.path.isfile(os.path.join(os.path.dirname(path), os.path.basename(UNTRAINED_MARKER))):
        warn("this model was retrained on an untrained backbone (retrain.py --weights none): "
             "its predictions are near chance; it is for smoke runs only")
    return keras.models.load_model(path)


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


class DirectoryIterator:
    """Batches (images, one-hot labels) of a folder of class sub-folders, as numpy arrays.

    Like Keras 2's DirectoryIterator: `next(it)` gives the next batch and starts over after
    the last one; `len(it)` is the number of batches; `samples`, `filenames` (relative to
    the folder, in order), `classes` and `class_indices` describe the images. `dataset` is
    the same data as a tf.data.Dataset (one pass).
    """

    def __init__(self, directory, image_data_generator, target_size=(256, 256), classes=None,
                 class_mode="categorical", batch_size=32, shuffle=True, seed=None,
                 interpolation="nearest"):
        if classes is None:
            classes = sorted(d for d in os.listdir(directory)
                             if os.path.isdir(os.path.join(directory, d))) \
                if os.path.isdir(directory) else []
        if class_mode not in {"categorical", None}:
            raise ValueError("class_mode must be 'categorical' or None")
        self.directory = directory
        self.class_indices = {name: i for i, name in enumerate(classes)}
        self.num_classes = len(classes)
        self.filenames, labels = _list_class_images(directory, classes)
        self.filepaths = [os.path.join(directory, f) for f in self.filenames]
        self.classes = np.array(labels, dtype=np.int32)
        self.samples = len(self.filenames)
        self.batch_size = batch_size
        self.target_size = tuple(target_size)
        preprocess = image_data_generator.preprocessing_function

        def load(path, label):
            image = decode_image_bytes(tf.io.read_file(path))
            image = tf.image.resize(image, self.target_size, method=interpolation)
            if preprocess is not None:
                image = preprocess(image)
            if class_mode is None:
                return image
            return image, tf.one_hot(label, self.num_classes)

        ds = tf.data.Dataset.from_tensor_slices((self.filepaths, self.classes))
        if shuffle:
            ds = ds.shuffle(self.samples, seed=seed, reshuffle_each_iteration=True)
        self.dataset = ds.map(load, num_parallel_calls=tf.data.AUTOTUNE) \
            .batch(batch_size).prefetch(tf.data.AUTOTUNE)
        self._batches = None

    def __len__(self):
        return math.ceil(self.samples / self.batch_size)

    def __iter__(self):
        return self

    def __next__(self):
        if self._batches is None:
            self._batches = iter(self.dataset.repeat())
        try:
            batch = next(self._batches)
        except tf.errors.OpError:
            self._raise_unreadable()
            raise
        return tuple(t.numpy() for t in batch) if isinstance(batch, tuple) else batch.numpy()

    def _raise_unreadable(self):
        """Find the file that failed to decode and say which (tf.data's error does not)."""
        for path in self.filepaths:
            try:
                decode_image_bytes(tf.io.read_file(path))
            except tf.errors.OpError as exc:
                raise InputError(f"could not decode {path}: {exc.message}") from None


class ImageDataGenerator:
    """The part of Keras 2's ImageDataGenerator this homework uses: a preprocessing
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
