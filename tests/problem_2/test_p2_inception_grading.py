"""Problem 2 on the real network and the real tools (grader-only, slower).

- Inception-v3 (weights=None, no download) has the interface the kit relies on: a 2048
  bottleneck, its last convolution block mixed10 at layers[-2] with K = 8 at 299 x 299.
- The TensorBoard logs that retrain.py writes (given code) are read back by a real
  `tensorboard` server: per-batch scalars, and an op graph in which mixed10, the global
  average pooling it feeds and the classifier can be found (handout parts iv and ix).
- End to end (check 2.iv, no points): retrain, classify and the three detect schemes, as
  commands, on a few images of the course data set with an untrained backbone. It runs the
  submission's files as they are, so a mistake in any part can fail it: its message names them.
"""
import io
import json
import re
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from grader import kit
from grader.feedback import script_failure
from grader.kit import explain, load, make_problem_dir, run_script, shared_dataset
from problem_2 import bars_p2
from problem_2 import probes_p2_grading as probes
from problem_2.p2_support import IMG_SIZE, region_offsets, smooth_image, windows_differ, write_image

tf = pytest.importorskip("tensorflow")
keras = pytest.importorskip("keras")


@pytest.fixture(scope="module")
def inception():
    """Inception-v3 as retrain.py builds it, with random weights drawn from a seed of this run (a
    worker builds the same network from the seed: no 90 MB of weights to pass), and the
    classifier (kernel, bias) of a full model on it."""
    seed = secrets.randbelow(2**31)
    keras.utils.set_random_seed(seed)
    base = keras.applications.InceptionV3(input_shape=(IMG_SIZE, IMG_SIZE, 3), include_top=False,
                                          pooling="avg", weights=None)
    base.seed = seed
    rng = np.random.default_rng(0)
    kernel = rng.normal(0, 0.05, (2048, 3)).astype(np.float32)
    bias = np.zeros(3, np.float32)
    return base, kernel, bias


def test_inception_v3_has_the_interface_the_kit_uses(inception):
    base, _, _ = inception
    assert tuple(base.output.shape) == (None, 2048), "bottleneck vectors of size 2048"
    last_conv = base.layers[-2]
    assert last_conv.name == "mixed10"
    assert tuple(last_conv.output.shape) == (None, 8, 8, 2048), "K = 8 at 299 x 299"
    assert isinstance(base.layers[-1], keras.layers.GlobalAveragePooling2D)


@pytest.mark.slow
@pytest.mark.part("2.x", points=1)
def test_conv_on_inception_v3_gives_8x8_regions(inception):
    w = kit.worker("2.x")
    base, kernel, bias = inception
    with explain("Problem 2 (x): on Inception-v3 at 299 x 299, "
                 "compute_convolutional_KxK_classification must classify the 8 x 8 regions of "
                 "mixed10, the last convolution: the mean of their scores is the whole image's."):
        folder = w.new_dir("inception")
        path = write_image(folder / "img.jpg", smooth_image(240, 320, seed=1))
        # The worker builds the same Inception-v3 from this fixture's seed, and the full model
        # Sequential([base, classifier, softmax]) with its classifier (kernel, bias).
        out = np.asarray(w.call(probes.inception_conv_regions, path, base.seed, kernel, bias))
        assert out.shape == (8, 8, 3), f"K = 8 for Inception-v3 at 299 x 299, got shape {out.shape}"
        # Near-uniform scores of a random network would let one constant pass the mean below.
        assert windows_differ(out), (
            f"every region got the same scores {np.round(out[0, 0], 4).tolist()} on an image whose "
            "regions differ: each region must be classified")
        image = tf.image.resize(tf.io.decode_jpeg(tf.io.read_file(str(path))), (IMG_SIZE, IMG_SIZE))
        # One eager call: predict_on_batch would trace the whole network for a single image.
        pooled = np.asarray(base(image[None] / 127.5 - 1, training=False), np.float64)[0]
        logits = pooled @ kernel + bias
        _, d = region_offsets(out, logits)
        assert np.allclose(d, 0, atol=bars_p2.INCEPTION_CONV_TOL), (
            f"the mean of the 8x8 regions' scores must be the pooled image's scores "
            f"{np.round(logits, 4).tolist()}; they differ by {np.round(d, 4).tolist()}")


# ---- TensorBoard ---------------------------------------------------------------------------

def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def tensorboard_command(logdir, port):
    exe = Path(sys.executable).with_name("tensorboard")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "tensorboard.main"]
    return cmd + ["--logdir", str(logdir), "--host", "127.0.0.1", "--port", str(port),
                  "--reload_interval", "1"]


class TensorBoard:
    """A real `tensorboard` server on 127.0.0.1 for the test's duration (always stopped)."""

    def __init__(self, logdir, tmp_path):
        self.port = free_port()
        self.log = open(tmp_path / "tensorboard.log", "w+")
        self.proc = subprocess.Popen(tensorboard_command(logdir, self.port), stdout=self.log,
                                     stderr=subprocess.STDOUT)

    def get(self, route, **params):
        url = f"http://127.0.0.1:{self.port}{route}"
        if params:
            url += "?" + urllib.parse.urlencode(params)
        with urllib.request.urlopen(url, timeout=30) as response:
            return response.read().decode("utf-8")

    def wait_for(self, ready, what, timeout=90):
        """Poll ready() (None until ready) while the server starts and loads the logs."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                pytest.fail(f"tensorboard exited ({self.proc.returncode}):\n{self.output()}")
            try:
                result = ready()
                if result is not None:
                    return result
            except (urllib.error.URLError, ConnectionError, socket.timeout, ValueError):
                pass  # not listening or not loaded yet
            time.sleep(0.5)
        pytest.fail(f"tensorboard did not serve {what} within {timeout} s:\n{self.output()}")

    def output(self):
        self.log.seek(0)
        return self.log.read()[-3000:]

    def stop(self):
        self.proc.terminate()
        try:
            self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=15)
        self.log.close()


def test_tensorboard_serves_scalars_and_the_full_model_graph(inception, tmp_path, monkeypatch):
    retrain = load(2, "retrain", source="ref")
    base, kernel, bias = inception
    classifier = keras.layers.Dense(3, name="classifier")
    model = keras.Sequential([base, classifier, keras.layers.Softmax()])
    model(np.zeros((1, IMG_SIZE, IMG_SIZE, 3), np.float32))
    classifier.set_weights([kernel, bias])
    logdir = tmp_path / "retrain_logs"
    monkeypatch.setattr(retrain, "LOG_DIR", str(logdir))
    # The given logging code of retrain(): per-batch scalars of a short training run ...
    features = keras.Input((2048,))
    head = keras.Model(features, keras.layers.Softmax()(keras.layers.Dense(3, name="classifier")(features)))
    rng = np.random.default_rng(0)
    x = rng.normal(size=(40, 2048)).astype(np.float32)
    y = np.eye(3, dtype=np.float32)[rng.integers(0, 3, 40)]
    batches = tf.data.Dataset.from_tensor_slices((x, y)).batch(10).repeat()
    retrain.fit_classifier(head, keras.losses.CategoricalCrossentropy(),
                           keras.metrics.CategoricalAccuracy(), batches, 6)
    # ... and the op graph of the full model.
    retrain.write_graph(model, str(logdir))

    board = TensorBoard(logdir, tmp_path)
    try:
        def graph_listed():
            info = json.loads(board.get("/data/plugin/graphs/info"))
            tags = info.get("graph", {}).get("tags", {})
            return info if tags.get("full_model", {}).get("op_graph") else None

        info = board.wait_for(graph_listed, "the op graph of run 'graph'")
        assert info["graph"]["run_graph"], "the graph with tensor shapes is written too"
        pbtxt = board.get("/data/plugin/graphs/graph", run="graph", tag="full_model")

        def batch_loss():
            values = json.loads(board.get("/data/plugin/scalars/scalars", run="train",
                                          tag="batch_loss"))
            return values if len(values) >= 6 else None

        losses = board.wait_for(batch_loss, "the per-batch loss of run 'train'")
        accuracy = json.loads(board.get("/data/plugin/scalars/scalars", run="train",
                                        tag="batch_categorical_accuracy"))
        shaped = board.get("/data/plugin/graphs/graph", run="graph")
    finally:
        board.stop()

    steps = [step for _, step, _ in losses]
    assert steps[:6] == list(range(steps[0], steps[0] + 6)), "one loss value per batch"
    assert len(accuracy) >= 6
    from google.protobuf import text_format
    from tensorboard.compat.proto import graph_pb2

    graph = text_format.Parse(pbtxt, graph_pb2.GraphDef())
    # (In one pytest process the trace may also hold graphs traced by earlier tests.)
    nodes = {n.name: n for n in graph.node}
    mixed10 = {name for name in nodes if "/mixed10/" in name and nodes[name].op == "ConcatV2"}
    assert mixed10, "the graph has the last convolution block mixed10"
    pooling = {n.name for n in graph.node if n.op == "Mean"
               and any(inp.split(":")[0] in mixed10 for inp in n.input)}
    assert pooling and all("global_average_pooling" in name for name in pooling), \
        "mixed10 feeds the global average pooling (a Mean over the K x K regions)"
    matmul = [n for n in graph.node if n.op == "MatMul" and "/classifier/" in n.name
              and n.input[0].split(":")[0] in pooling]
    assert matmul, "the pooled 2048-vector feeds the classifier"
    prefix = matmul[0].name.split("/classifier/")[0]
    assert any(n.op == "Softmax" and n.name.startswith(prefix) for n in graph.node), \
        "the softmax ends the model"
    # The run graph carries tensor shapes: the bottleneck of ? x 2048 feeds the classifier.
    shaped_graph = text_format.Parse(shaped, graph_pb2.GraphDef())
    mean = next(n for n in shaped_graph.node if n.op == "Mean" and "global_average_pooling" in n.name)
    dims = [d.size for d in mean.attr["_output_shapes"].list.shape[0].dim]
    assert dims == [-1, 2048], f"the bottleneck's shape in the graph is {dims}"


# ---- end to end ------------------------------------------------------------------------------

def copy_subset(src, dst, per_class):
    for cls in ("cat", "dog", "neg"):
        (dst / cls).mkdir(parents=True)
        for f in sorted((src / cls).glob("*.jpg"))[:per_class]:
            shutil.copy2(f, dst / cls / f.name)


@pytest.mark.slow
@pytest.mark.needs_shared
@pytest.mark.e2e("2.iv", causes=("2.i", "2.ii", "2.iii", "2.vi", "2.vii", "2.x", "2.xii"))
def test_end_to_end_commands_on_the_course_images(tmp_path):
    data = shared_dataset("P2_cats_and_dogs")
    work = make_problem_dir(tmp_path, 2)
    copy_subset(data / "train", work / "datasets" / "train", 2)
    copy_subset(data / "test", work / "datasets" / "test", 2)
    image = sorted((data / "catswithdogs").glob("*.jpg"))[0]
    plots = tmp_path / "plots"

    def run(args, timeout=180):
        result = run_script(work, args, timeout=timeout)
        if result.returncode != 0 and "stand-in" in args and "not found: stand-in" in result.stderr:
            # a retrain.py from before --weights stand-in: the untrained Inception-v3 (slower)
            args = [a if a != "stand-in" else "none" for a in args]
            result = run_script(work, args, timeout=timeout)
        if result.returncode != 0:
            pytest.fail("Problem 2 (iv): " + script_failure(
                f"python {' '.join(map(str, args))}", result, hide=[work, tmp_path]), pytrace=False)
        return result.stdout + result.stderr

    # The stand-in backbone (Inception-v3's interface: 8 x 8 x 2048 "mixed10", a 2048-vector)
    # makes this a check that the scripts work together, in seconds; the parts' own tests run
    # the real Inception-v3 where its shapes matter.
    out = run(["retrain.py", "--image_dir", "datasets/train", "--weights", "stand-in", "--steps", "20"])
    assert "near chance" in out, "an untrained backbone must say accuracy will be near chance"
    for run_dir in ("train", "graph"):
        assert list((work / "retrain_logs" / run_dir).glob("events.out.tfevents.*")), run_dir
    # The saved model is judged here, not the script's word: loaded (safe mode) from the bytes
    # it wrote, it classifies a copy of the test images that only this process can write.
    model = saved_model(kit.read_output(work, "trained_models/trained.keras", 256 << 20), tmp_path)
    mine = Path(tempfile.mkdtemp(prefix="kit-2iv-"))  # root-only (0700)
    copy_subset(data / "test", mine, 2)
    wrong, n = misclassified(model, mine)

    out = run(["classify.py", "--test_image_dir", "datasets/test/"])
    m = re.search(r"Evaluated on (\d+) samples\.", out)
    assert m and int(m.group(1)) == n, f"Problem 2 (iv): classify.py must say 'Evaluated on {n} samples.'"
    m = re.search(r"Accuracy: ([\d.]+)\s*%", out)
    assert m, "Problem 2 (iv): classify.py printed no 'Accuracy: X%' line"
    accuracy = 100.0 * (n - len(wrong)) / n
    assert abs(float(m.group(1)) - accuracy) <= bars_p2.PRINTED_ACCURACY_TOL, \
        (f"Problem 2 (iv): classify.py printed {m.group(1)}% accuracy; the saved model classifies "
         f"{n - len(wrong)} of the {n} test images right ({accuracy:.1f}%)")
    printed = set(re.findall(r"((?:cat|dog|neg)/[^\s/]+\.jpg)", out))
    assert printed == wrong, \
        f"Problem 2 (iv): classify.py names {sorted(printed)} as misclassified, the saved model misclassifies {sorted(wrong)}"

    for scheme, plot in [("brute", "detect.png"), ("conv", "detect.png"),
                         ("saliency", "saliency.png")]:
        (plots / plot).unlink(missing_ok=True)
        run(["detect.py", "--scheme", scheme, "--image", str(image)])
        assert is_png(kit.read_output(plots, plot)), f"--scheme {scheme} must write ../plots/{plot} (a PNG image)"


def saved_model(data: bytes, folder: Path):
    """The full model from the bytes of its .keras file, loaded in safe mode from a file here."""
    from grader import artifacts
    try:
        return artifacts.load_keras(data, folder)
    except Exception as exc:  # noqa: BLE001 (any error of the file is the submission's)
        pytest.fail(f"Problem 2 (iv): trained_models/trained.keras does not load in safe mode: "
                    f"{type(exc).__name__}: {exc}"[:1500], pytrace=False)


def misclassified(model, folder):
    """The test images the model gets wrong ("cat/x.jpg"), and how many there are, read as
    classify.py's given generator reads them."""
    utils = load(2, "utils")
    gen = utils.image_generator.flow_from_directory(
        str(folder), target_size=(IMG_SIZE, IMG_SIZE), classes=utils.LABELS, batch_size=1,
        shuffle=False, interpolation="bilinear")
    wrong = set()
    for filename in gen.filenames:
        image, label = next(gen)
        if int(np.argmax(model.predict_on_batch(image)[0])) != int(np.argmax(label[0])):
            wrong.add(filename.replace("\\", "/"))
    return wrong, gen.samples


def is_png(data: bytes) -> bool:
    from PIL import Image
    try:
        with Image.open(io.BytesIO(data)) as img:
            return img.format == "PNG" and min(img.size) > 16
    except Exception:  # noqa: BLE001
        return False
