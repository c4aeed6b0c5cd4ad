"""Probes of Problem 1's grader-only tests (test_svm_grading.py): they run in the worker.

They return raw values only; every check and expected value is in the test. TensorFlow is
imported where a probe runs (the test process starts without it).
"""
import numpy as np

from grader.sandbox.worker import runtime


def loss_gradients(y_est, y, W, lam):
    """d mean(loss) / d y_est and d mean(loss) / d W from GradientTape (None where the tape
    has no gradient), on variables of the arrays' own dtype."""
    import tensorflow as tf
    svm_tf = runtime.module("svm_tf")
    y_est, W = tf.Variable(y_est), tf.Variable(W)
    with tf.GradientTape() as tape:
        value = tf.reduce_mean(svm_tf.loss(y_est, tf.constant(y), W, lam))
    g_est, g_W = tape.gradient(value, [y_est, W])
    return {"g_est": g_est, "g_W": g_W}


def train_from_weights(data, epochs, W, b):
    """svm(data, epochs=epochs) with every SVM it builds starting from W, b; returns its
    predictions and the final W, b of each SVM it built (in the order they were built)."""
    svm_tf = runtime.module("svm_tf")
    created = []

    class StartsFromWeights(svm_tf.SVM):
        def __init__(self, dim):
            super().__init__(dim)
            self.W.assign(np.asarray(W, dtype=np.float32))
            self.b.assign(np.asarray(b, dtype=np.float32))
            created.append(self)

    runtime.patch(svm_tf, "SVM", StartsFromWeights)
    y_pred = svm_tf.svm(data, epochs=epochs)
    return {"y_pred": y_pred, "W": [m.W.numpy() for m in created], "b": [m.b.numpy() for m in created]}
