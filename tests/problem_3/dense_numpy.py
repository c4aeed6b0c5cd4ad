"""A Keras stack of dense layers in numpy (float64): a network evaluated apart from Keras.

`describe` reads a model's layers as plain values (each layer's kind, activation and
weights); `forward` evaluates such a description, and `vjp` gives the gradient of
sum(d_out * V) with respect to each weight. The checks compute V(s), the policy of 3.vi and the
gradients they expect this way, from the network the code built. Networks of other layers are
described as "unsupported".
"""
import math

import numpy as np

# activation name -> (f(z), f'(z)), as Keras 3 defines them (leaky_relu: negative_slope 0.2)
_SELU_A, _SELU_L = 1.6732632423543772, 1.0507009873554805
_erf = np.vectorize(math.erf)


def _sigmoid(z):
    return 1 / (1 + np.exp(-z))


ACTIVATIONS = {
    "linear": (lambda z: z, lambda z: np.ones_like(z)),
    "relu": (lambda z: np.maximum(z, 0), lambda z: (z > 0).astype(z.dtype)),
    "tanh": (np.tanh, lambda z: 1 - np.tanh(z) ** 2),
    "sigmoid": (_sigmoid, lambda z: _sigmoid(z) * (1 - _sigmoid(z))),
    "elu": (lambda z: np.where(z > 0, z, np.expm1(z)), lambda z: np.where(z > 0, 1.0, np.exp(z))),
    "selu": (lambda z: _SELU_L * np.where(z > 0, z, _SELU_A * np.expm1(z)),
             lambda z: _SELU_L * np.where(z > 0, 1.0, _SELU_A * np.exp(z))),
    "softplus": (lambda z: np.logaddexp(0, z), _sigmoid),
    "softsign": (lambda z: z / (1 + np.abs(z)), lambda z: 1 / (1 + np.abs(z)) ** 2),
    "silu": (lambda z: z * _sigmoid(z), lambda z: _sigmoid(z) * (1 + z * (1 - _sigmoid(z)))),
    "leaky_relu": (lambda z: np.where(z > 0, z, 0.2 * z), lambda z: np.where(z > 0, 1.0, 0.2)),
    "gelu": (lambda z: 0.5 * z * (1 + _erf(z / math.sqrt(2))),
             lambda z: 0.5 * (1 + _erf(z / math.sqrt(2))) + z * np.exp(-z ** 2 / 2) / math.sqrt(2 * math.pi)),
    "exponential": (np.exp, np.exp),
}
ACTIVATIONS["swish"] = ACTIVATIONS["silu"]
ACTIVATIONS[None] = ACTIVATIONS["linear"]


def describe(model):
    """The layers of a Keras model as plain values: [{"kind": "dense",
    "activation", "kernel", "bias", "kernel_index", "bias_index"} | {"kind": "activation",
    "activation"} | {"kind": "identity"}], the indexes into model.trainable_variables; or
    [{"kind": "unsupported", "what": ...}] for any other network."""
    import keras
    index = {id(v): i for i, v in enumerate(model.trainable_variables)}
    described = []

    def walk(m):
        if not isinstance(m, keras.Sequential):
            return f"a {type(m).__name__} that is not a keras.Sequential"
        for layer in m.layers:
            name = type(layer).__name__
            if isinstance(layer, keras.Sequential):
                why = walk(layer)
                if why:
                    return why
            elif name == "Dense":
                act = getattr(layer.activation, "__name__", None)
                if act not in ACTIVATIONS or not layer.trainable:
                    return f"a Dense layer with activation {act!r}" if layer.trainable else "a frozen Dense layer"
                described.append({"kind": "dense", "activation": act,
                                  "kernel": np.asarray(layer.kernel), "kernel_index": index.get(id(layer.kernel)),
                                  "bias": None if layer.bias is None else np.asarray(layer.bias),
                                  "bias_index": None if layer.bias is None else index.get(id(layer.bias))})
            elif name == "ReLU":
                if layer.max_value is not None or float(layer.negative_slope) or float(layer.threshold):
                    return "a ReLU layer with options"
                described.append({"kind": "activation", "activation": "relu"})
            elif name == "Activation":
                act = getattr(layer.activation, "__name__", None)
                if act not in ACTIVATIONS:
                    return f"an Activation layer {act!r}"
                described.append({"kind": "activation", "activation": act})
            elif name in ("InputLayer", "Dropout", "Flatten"):
                described.append({"kind": "identity"})  # as self.nn(x) runs them (inference; 2-D)
            else:
                return f"a {name} layer"
        return None

    why = walk(model)
    if why is None and any(layer["kind"] == "dense" for layer in described):
        return described
    return [{"kind": "unsupported", "what": why or "no Dense layer"}]


def supported(description) -> bool:
    return bool(description) and description[0].get("kind") != "unsupported"


def why_unsupported(description) -> str:
    return description[0].get("what", "?") if description else "no layers"


def forward(description, x):
    """V(x) of a described network, and what vjp needs (each layer's input and pre-activation)."""
    a = np.asarray(x, np.float64)
    tape = []
    for layer in description:
        if layer["kind"] == "dense":
            z = a @ np.asarray(layer["kernel"], np.float64)
            if layer["bias"] is not None:
                z = z + np.asarray(layer["bias"], np.float64)
            tape.append((layer, a, z))
            a = ACTIVATIONS[layer["activation"]][0](z)
        elif layer["kind"] == "activation":
            tape.append((layer, a, a))
            a = ACTIVATIONS[layer["activation"]][0](a)
    return a, tape


def vjp(description, x, d_out, n_variables):
    """The gradient of sum(d_out * V(x)) with respect to each trainable variable (a list of
    n_variables arrays, by trainable_variables index; None where the network does not use it)."""
    _, tape = forward(description, x)
    grads = [None] * n_variables
    g = np.asarray(d_out, np.float64)
    for layer, a_in, z in reversed(tape):
        g = g * ACTIVATIONS[layer["activation"]][1](z)
        if layer["kind"] == "dense":
            if layer["kernel_index"] is not None:
                grads[layer["kernel_index"]] = a_in.T @ g
            if layer["bias"] is not None and layer["bias_index"] is not None:
                grads[layer["bias_index"]] = g.sum(axis=0)
            g = g @ np.asarray(layer["kernel"], np.float64).T
    return grads
