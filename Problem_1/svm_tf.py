"""Problem 1: a soft-margin linear SVM in TensorFlow, basis functions, and HOG + SVM.

    python svm_tf.py --type linear
    python svm_tf.py --type non_linear
    python svm_tf.py --type circle --feature custom
    python svm_tf.py --type hog

Plots go to ../plots/, the trained HOG model to hog_model/ (both resolved from this file's
folder, so the script may be started from anywhere).
"""
import argparse
import os
import sys
from pathlib import Path

from HOG import hog_descriptor  # first: HOG.py loads TensorFlow without its start-up notices

import matplotlib

if os.name != "nt" and not os.environ.get("DISPLAY") and not os.environ.get("MPLBACKEND"):
    matplotlib.use("Agg")  # no screen: plots are only written to files
import matplotlib.pyplot as plt
import numpy as np
import tensorflow as tf

from utils import (DATASET_KEYS, DataSetError, DataSetNotFound,  # noqa: F401
                   generate_data_basis, generate_data_lin, generate_data_non_lin, maybe_makedirs,
                   plot_results, read_pedestrian_dataset, shown, stub_error, toy_data)
from utils import make_circles, make_moons  # noqa: F401  (regions may use what utils offers)

# The handout's paths, relative to this Problem folder (not to the current directory).
HERE = Path(__file__).resolve().parent
DATA_PATH = HERE / "pedestrian_dataset.npz"
HOG_MODEL_PATH = HERE / "hog_model" / "svm.weights.h5"
MISCLASS_PATH = HERE / "hog_misclass_idx.npy"
PLOTS_DIR = HERE.parent / "plots"


def identity_phi(x):
    """The identity basis function: the SVM sees the raw inputs."""
    return x


def circle_phi(x):
    """Basis function for the 'circle' data set. x: (n, 2) array; returns (n, d) features."""
    ######### Your code starts here #########
    # Problem 1 (vi): map each point to features in which the two classes of the circle
    # data set are linearly separable (look at where the +1 and -1 points lie).
    # You may keep the original columns; return a float32 array of shape (n, d).
    x = np.asarray(x, dtype=np.float32)
    phi = np.concatenate([x, x[:, :1] * x[:, 1:2]], axis=1)
    ######### Your code ends here #########
    return phi


def inner_circle_phi(x):
    """Basis function for the 'inner_circle' data set. x: (n, 2) array; returns (n, d) features."""
    ######### Your code starts here #########
    # Problem 1 (vi): map each point to features in which the inner and the outer ring
    # are linearly separable. Return a float32 array of shape (n, d).
    x = np.asarray(x, dtype=np.float32)
    radius_sq = np.sum(np.square(x), axis=1, keepdims=True)
    phi = np.concatenate([x, radius_sq], axis=1)
    ######### Your code ends here #########
    return phi


class SVM(tf.keras.Model):
    """Linear SVM: decision value x W - b for row-vector data points x."""

    def __init__(self, dim):
        super().__init__()
        self.W = self.add_weight(shape=(dim, 1), name="W",
                                 initializer=tf.keras.initializers.RandomNormal(stddev=1.0))
        self.b = self.add_weight(shape=(1,), name="b", initializer="zeros")

    def call(self, x, is_prediction=True):
        """x: (n, dim). Training (is_prediction=False): y_est = xW - b of shape (n, 1).
        Prediction: labels sgn(xW - b) in {-1, +1} of shape (n, 1)."""
        ######### Your code starts here #########
        # Problem 1 (ii): compute y_est = xW - b with self.W and self.b (tf.matmul).
        # If is_prediction, turn it into labels in {-1, +1} instead (send a value of
        # exactly 0 to +1, so that no label is 0; tf.where helps).
        y_est = tf.matmul(x, self.W) - self.b
        if is_prediction:
            y_est = tf.where(y_est >= 0.0, 1.0, -1.0)
        ######### Your code ends here #########
        return y_est


def loss(y_est, y, W, lam):
    """Soft-margin SVM loss, Eq. (1): mean hinge loss + lam * ||W||^2.

    y_est: (n, 1) decision values xW - b; y: (n, 1) labels in {-1, +1}; W: (dim, 1).
    """
    ######### Your code starts here #########
    # Problem 1 (ii): the mean over the batch of max(0, 1 - y * y_est), plus lam times the
    # squared L2 norm of W. The bias b is not regularised.
    hinge = tf.reduce_mean(tf.maximum(0.0, 1.0 - y * y_est))
    total_loss = hinge + lam * tf.reduce_sum(tf.square(W))
    ######### Your code ends here #########
    return total_loss


def svm(data, basis_function=identity_phi, epochs=10, ret_dec_p=False):
    """Train an SVM on data['x_train'], report on data['x_eval'], predict data['x_pred'].

    Returns the predicted labels (n_pred, 1); with ret_dec_p also the slope and intercept
    of the 2-D decision line x2 = slope * x1 + intercept.
    """
    params = {
        "train_batch_size": 32,
        "eval_batch_size": 32,
        ######### Your code starts here #########
        # Problem 1 (ii): choose the hyperparameters: the learning rate 'lr' of the SGD
        # optimizer and the regularisation weight 'lam' of the loss.
        # (Given code below builds SGD(learning_rate=params['lr']): Keras 3 has no lr=.)
        "lr": 0.1,
        "lam": 5e-3,
        ######### Your code ends here #########
    }
    x_train = np.asarray(basis_function(data["x_train"]), dtype=np.float32)
    x_eval = np.asarray(basis_function(data["x_eval"]), dtype=np.float32)
    x_pred = np.asarray(basis_function(data["x_pred"]), dtype=np.float32)
    y_train = np.asarray(data["y_train"], dtype=np.float32).reshape(-1, 1)
    y_eval = np.asarray(data["y_eval"], dtype=np.float32).reshape(-1, 1)

    model = SVM(x_train.shape[1])
    missing = [k for k in ("lr", "lam") if k not in params]
    if missing:  # the handout's order: SVM.call and loss first (a stub there says so), then these
        try:
            loss(model(x_train[:1], is_prediction=False), y_train[:1], model.W, 0.0)
        except NotImplementedError as exc:  # Keras wraps a stub's message in a report: unwrap it
            raise stub_error(exc) from None
        raise NotImplementedError(f"Problem 1 (ii): set {missing} in svm()'s params")
    optimizer = tf.keras.optimizers.SGD(learning_rate=params["lr"])

    train_loss = tf.keras.metrics.Mean(name="train_loss")
    train_accuracy = tf.keras.metrics.Accuracy(name="train_accuracy")
    eval_loss = tf.keras.metrics.Mean(name="eval_loss")
    eval_accuracy = tf.keras.metrics.Accuracy(name="eval_accuracy")

    def train_step(x, y):
        """One SGD step on a batch, then update the training metrics."""
        ######### Your code starts here #########
        # Problem 1 (ii): under a tf.GradientTape, run the model in training mode
        # (is_prediction=False) and compute the loss (use params['lam']; if your loss
        # returns one value per sample, average it). Take the gradient with respect to
        # model.trainable_variables and apply it with the optimizer. Finally compute the
        # predicted labels y_pred of the batch.
        # Keras 3 optimizers have no minimize(): apply the tape's gradients yourself.
        with tf.GradientTape() as tape:  # records the forward pass for the gradient
            y_est = model(x, is_prediction=False)
            current_loss = tf.reduce_mean(loss(y_est, y, model.W, params["lam"]))
        grads = tape.gradient(current_loss, model.trainable_variables)
        optimizer.apply_gradients(zip(grads, model.trainable_variables))
        y_pred = model(x, is_prediction=True)
        ######### Your code ends here #########
        train_loss.update_state(current_loss)
        train_accuracy.update_state(tf.reshape(y, [-1]), tf.reshape(y_pred, [-1]))

    def eval_step(x, y):
        """Loss and predicted labels on an evaluation batch, then update the eval metrics."""
        ######### Your code starts here #########
        # Problem 1 (ii): like train_step, without the tape and without an optimizer step:
        # compute current_loss and the predicted labels y_pred of the batch.
        y_est = model(x, is_prediction=False)
        current_loss = tf.reduce_mean(loss(y_est, y, model.W, params["lam"]))
        y_pred = model(x, is_prediction=True)
        ######### Your code ends here #########
        eval_loss.update_state(current_loss)
        eval_accuracy.update_state(tf.reshape(y, [-1]), tf.reshape(y_pred, [-1]))

    # One compiled graph per epoch, batches cut from a fresh random order of the training
    # set (shuffled anew every epoch). Slicing tensors in the graph costs ~70 us a batch on a
    # laptop CPU; iterating a tf.data.Dataset costs ~0.5 ms a batch, 10x the SVM step itself.
    x_train_t, y_train_t = tf.constant(x_train), tf.constant(y_train)
    x_eval_t, y_eval_t = tf.constant(x_eval), tf.constant(y_eval)
    train_bs, eval_bs = params["train_batch_size"], params["eval_batch_size"]

    @tf.function
    def run_epoch():
        order = tf.random.shuffle(tf.range(len(x_train)))
        for i in tf.range(0, len(x_train), train_bs):
            batch = order[i:i + train_bs]
            train_step(tf.gather(x_train_t, batch), tf.gather(y_train_t, batch))
        for i in tf.range(0, len(x_eval), eval_bs):
            eval_step(x_eval_t[i:i + eval_bs], y_eval_t[i:i + eval_bs])

    template = "Epoch {}, Loss: {:.4f}, Accuracy: {:.2f}%, Val Loss: {:.4f}, Val Accuracy: {:.2f}%"
    for epoch in range(epochs):
        for metric in (train_loss, train_accuracy, eval_loss, eval_accuracy):
            metric.reset_state()
        try:
            run_epoch()
        except NotImplementedError as exc:  # a stub traced inside run_epoch: drop TF's wrapping
            raise stub_error(exc) from None
        print(template.format(epoch + 1, float(train_loss.result()),
                              100 * float(train_accuracy.result()),
                              float(eval_loss.result()), 100 * float(eval_accuracy.result())))

    y_pred = np.asarray(model(tf.constant(x_pred), is_prediction=True)).reshape(-1, 1)

    if data.get("name") == "hog":
        maybe_makedirs(HOG_MODEL_PATH.parent)
        model.save_weights(str(HOG_MODEL_PATH))
        print(f"Saved the trained SVM to {shown(HOG_MODEL_PATH)}")

    if ret_dec_p:
        # x W - b = 0  <=>  x2 = -(w1 / w2) x1 + b / w2
        w = np.asarray(model.W).ravel()
        b = float(np.asarray(model.b).ravel()[0])
        return y_pred, -w[0] / w[1], b / w[1]
    return y_pred


def load_pedestrian_dataset(path=DATA_PATH):
    """Read and check the pedestrian data set: six uint8 arrays (n, 128, 64, 3)."""
    return read_pedestrian_dataset(path)


def get_hog_data(path=DATA_PATH):
    """HOG features and labels (+1 pedestrian, -1 not) of the three splits.

    Returns (x_train, y_train), (x_eval, y_eval), (x_pred, y_true); x: (n, 1152) HOG
    descriptors, y: (n, 1), positives first.
    """
    data = load_pedestrian_dataset(path)
    ######### Your code starts here #########
    # Problem 1 (viii): for each split (train, eval, test), stack its positive and then its
    # negative images (np.concatenate), compute their HOG descriptors with hog_descriptor
    # (one call per split: it takes a whole batch), and build the matching labels of shape
    # (n, 1): +1 for pedestrians, -1 for the rest.
    def split(name):
        pos, neg = data[name + "_pos"], data[name + "_neg"]
        features = np.asarray(hog_descriptor(np.concatenate([pos, neg], axis=0)))
        labels = np.concatenate([np.ones((len(pos), 1)), -np.ones((len(neg), 1))], axis=0)
        return features, labels

    x_train, y_train = split("train")
    x_eval, y_eval = split("eval")
    x_pred, y_true = split("test")
    ######### Your code ends here #########
    return (x_train, y_train), (x_eval, y_eval), (x_pred, y_true)


def main(argv=None):
    parser = argparse.ArgumentParser(description="Problem 1: SVM in TensorFlow")
    parser.add_argument("--type", default="linear",
                        choices=["linear", "non_linear", "circle", "inner_circle", "hog"],
                        help="data set to train on")
    parser.add_argument("--feature", default="identity", choices=["identity", "custom"],
                        help="basis function for circle / inner_circle")
    parser.add_argument("--data", default=str(DATA_PATH),
                        help="pedestrian data set for --type hog (default: pedestrian_dataset.npz "
                             "in the Problem_1 folder)")
    parser.add_argument("--seed", type=int, default=1, help="random seed (default: %(default)s)")
    args = parser.parse_args(argv)
    try:
        run(args)
    except NotImplementedError as exc:
        # A part still to do (the starter's stub, also when TensorFlow wraps it while tracing
        # train_step): say which, not a traceback. Any other NotImplementedError (TensorFlow's
        # own, e.g. a numpy call on a tensor inside loss) keeps its traceback: file and line.
        stub = stub_error(exc)
        if stub is exc:
            raise
        sys.exit(f"svm_tf.py: {stub} (fill in its region in svm_tf.py)")


def run(args):
    tf.keras.utils.set_random_seed(args.seed)

    if args.type in ("linear", "non_linear"):
        generate = generate_data_lin if args.type == "linear" else generate_data_non_lin
        data, y_true = toy_data(generate)
        data["name"] = args.type
        epochs = 10 if args.type == "linear" else 20
        y_pred, slope, intercept = svm(data, epochs=epochs, ret_dec_p=True)
        plot_results(data["x_pred"], y_true, y_pred, f"SVM, {args.type} data",
                     PLOTS_DIR / f"svm_{args.type}.png", line=(slope, intercept))
    elif args.type in ("circle", "inner_circle"):
        data, y_true = toy_data(lambda n: generate_data_basis(args.type, n))
        data["name"] = args.type
        phi = identity_phi
        if args.feature == "custom":
            phi = circle_phi if args.type == "circle" else inner_circle_phi
        y_pred = svm(data, basis_function=phi, epochs=10)
        plot_results(data["x_pred"], y_true, y_pred, f"SVM, {args.type} data, {args.feature} features",
                     PLOTS_DIR / f"svm_basis_{args.type}_{args.feature}.png")
    else:
        try:
            (x_train, y_train), (x_eval, y_eval), (x_pred, y_true) = get_hog_data(args.data)
        except (DataSetNotFound, DataSetError) as exc:  # the data file, not the code: no traceback
            sys.exit(f"error: {exc}")
        data = {"x_train": x_train, "y_train": y_train, "x_eval": x_eval, "y_eval": y_eval,
                "x_pred": x_pred, "name": "hog"}
        y_pred = svm(data, epochs=600)
        wrong = np.ravel(y_pred) != np.ravel(y_true)
        print(f"Test accuracy: {100.0 * np.mean(~wrong):.2f}% on {len(wrong)} test images")
        np.save(MISCLASS_PATH, np.flatnonzero(wrong))
        print(f"Indices of the misclassified test images saved to {shown(MISCLASS_PATH)}")


if __name__ == "__main__":
    main()
