"""Probes of Problem 1's self-checks: they run in the worker (see tests/sandbox.py)."""
import sandbox


def call_output(W, b, x, is_prediction=False):
    svm_tf = sandbox.module("svm_tf")
    model = svm_tf.SVM(W.shape[0])
    model.W.assign(W)
    model.b.assign(b)
    return model(x, is_prediction=is_prediction)
