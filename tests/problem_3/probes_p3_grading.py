"""Probes of Problem 3's grader-only tests (test_a2c_grading.py): they run in the worker.

They return raw values of the submission's Critic: what its network and train_step return, its
weights, and its network's layers as plain values (dense_numpy.describe), from which the test
computes V(s), the TD error and the gradients itself. Only for a network of other layers do
they return its values' derivatives too (the test's fallback).
"""
import numpy as np

from grader.sandbox.worker import runtime
from problem_3 import probes_p3
from problem_3.dense_numpy import describe, supported


def critic_with_drawn_weights(seed, weight_seed, scale, state, state_next):
    """A new Critic (kept for probes_p3.train_step) whose every weight variable is drawn from
    N(0, scale) (a generator seeded weight_seed for each), and its V(s), V(s') (self.nn)."""
    critic = probes_p3.keep(probes_p3.new_critic(runtime.module("A2C"), seed))
    for v in critic.nn.trainable_variables:
        v.assign(np.random.default_rng(weight_seed).normal(0, scale, v.shape).astype(np.float32))
    return critic.nn(state), critic.nn(state_next), describe(critic.nn)


def critic_on_sgd(seed, learning_rate, state, state_next):
    """A new Critic (kept for sgd_step) with plain SGD in place of its optimizer. Returns whether
    it had an optimizer, its weights, V(s), V(s') and their Jacobians with respect to the
    weights (one array per weight variable, shaped value shape + variable shape)."""
    import tensorflow as tf  # here, not at the top: the test process imports this module too
    critic = probes_p3.keep(probes_p3.new_critic(runtime.module("A2C"), seed))
    had_optimizer = hasattr(critic, "optimizer")
    critic.optimizer = tf.keras.optimizers.SGD(learning_rate)
    variables = critic.nn.trainable_variables
    state, state_next = tf.constant(state), tf.constant(state_next)
    with tf.GradientTape(persistent=True) as tape:
        value, value_next = critic.nn(state), critic.nn(state_next)
    net = {"had_optimizer": had_optimizer, "weights": [v.numpy() for v in variables],
           "value": value, "value_next": value_next, "layers": describe(critic.nn)}
    if not supported(net["layers"]):
        net.update(d_value=tape.jacobian(value, variables), d_value_next=tape.jacobian(value_next, variables))
    return net


def sgd_step(state, reward, state_next):
    """One train_step of the kept critic; its weights afterwards."""
    critic = probes_p3._current["critic"]
    critic.train_step(state, reward, state_next)
    return [v.numpy() for v in critic.nn.trainable_variables]
