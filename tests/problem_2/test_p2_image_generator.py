"""utils.image_generator.flow_from_directory works as Keras 2's DirectoryIterator did (shipped).

Keras 2's iterator was a keras.utils.Sequence: next(gen), len(gen), gen[i], and model.predict /
evaluate / fit took it. Solutions of this homework use all of these; the kit's iterator is a
keras.utils.PyDataset, checked here with a small stand-in classifier (mean colour -> class).
"""
import numpy as np
import pytest

from kit import load
from problem_2.p2_support import BLUE, GREEN, RED, noise_image, write_image

tf = pytest.importorskip("tensorflow")
keras = pytest.importorskip("keras")
utils = load(2, "utils")
LABELS = ["cat", "dog", "neg"]
SIZE = (32, 40)  # the images' own size: no resizing, so pixels can be compared exactly


@pytest.fixture
def folder(tmp_path):
    """7 images: cat red, red, green; dog green, green; neg blue, red (2 misclassified)."""
    plan = {"cat": [RED, RED, GREEN], "dog": [GREEN, GREEN], "neg": [BLUE, RED]}
    paths = []
    for label, colours in plan.items():
        for k, colour in enumerate(colours):
            paths.append(write_image(tmp_path / label / f"{label}_{k}.png",
                                     noise_image(*SIZE, seed=k, base=colour, spread=5)))
    return tmp_path, paths


def flow(root, **kwargs):
    args = dict(target_size=SIZE, classes=LABELS, batch_size=3, shuffle=False)
    args.update(kwargs)
    return utils.image_generator.flow_from_directory(str(root), **args)


def expected_images(paths):
    return np.stack([np.asarray(tf.io.decode_png(tf.io.read_file(str(p))), np.float32)
                     for p in paths]) / 127.5 - 1


def colour_model():
    model = keras.Sequential([keras.Input((*SIZE, 3)), keras.layers.GlobalAveragePooling2D(),
                              keras.layers.Dense(3), keras.layers.Softmax()])
    model.layers[1].set_weights([10 * np.eye(3, dtype=np.float32), np.zeros(3, np.float32)])
    model.compile(optimizer=keras.optimizers.SGD(learning_rate=0.01),
                  loss=keras.losses.CategoricalCrossentropy(),
                  metrics=[keras.metrics.CategoricalAccuracy()])
    return model


def test_it_is_a_sequence_with_len_and_indexing(folder):
    root, paths = folder
    gen = flow(root)
    assert isinstance(gen, keras.utils.PyDataset)
    assert len(gen) == 3 and gen.samples == 7 and gen.batch_size == 3
    x = expected_images(paths)
    for i, rows in enumerate([slice(0, 3), slice(3, 6), slice(6, 7)]):
        images, labels = gen[i]
        np.testing.assert_allclose(images, x[rows], atol=1e-6)
        np.testing.assert_array_equal(labels, np.eye(3)[gen.classes[rows]])
    np.testing.assert_allclose(gen[-1][0], x[6:], atol=1e-6)
    with pytest.raises(IndexError):
        gen[3]


def test_next_and_keras2_next_go_round(folder):
    root, paths = folder
    gen = flow(root)
    first = next(gen)[0]
    gen.next()
    assert next(gen)[0].shape[0] == 1  # the last, partial batch
    np.testing.assert_allclose(next(gen)[0], first)  # then it starts over


def test_shuffled_passes_cover_every_image_once(folder):
    root, paths = folder
    gen = flow(root, shuffle=True, seed=3)
    names = list(gen.filenames)
    for _ in range(2):
        labels = np.concatenate([next(gen)[1] for _ in range(len(gen))])
        assert sorted(labels.argmax(1)) == sorted(gen.classes)
    assert list(gen.filenames) == names, "shuffling changes the batches' order, not filenames"


def test_model_predict_and_evaluate_take_it(folder):
    root, paths = folder
    model = colour_model()
    gen = flow(root, batch_size=1)
    probabilities = model.predict(gen, verbose=0)
    assert probabilities.shape == (7, 3)
    np.testing.assert_allclose(probabilities, model.predict(expected_images(paths), verbose=0),
                               atol=1e-5)
    loss, accuracy = model.evaluate(gen, verbose=0)
    assert accuracy == pytest.approx(5 / 7)
    images_only = flow(root, class_mode=None)
    assert model.predict(images_only, verbose=0).shape == (7, 3)


def test_model_fit_takes_it_and_reshuffles_each_epoch(folder):
    root, _ = folder
    model = colour_model()
    gen = flow(root, shuffle=True, seed=0)
    orders = []

    class Record(keras.callbacks.Callback):
        def on_epoch_begin(self, epoch, logs=None):
            orders.append(gen.index_array.copy())

    history = model.fit(gen, epochs=3, verbose=0, callbacks=[Record()])
    assert len(history.history["loss"]) == 3
    assert any(not np.array_equal(orders[0], o) for o in orders[1:]), "a new order per epoch"
