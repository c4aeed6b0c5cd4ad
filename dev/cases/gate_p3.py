"""Mutation / variant gate cases of Problem 3 (see dev/gate.py).

variant: different but valid code (the ways real students' solutions differ, real-student
style, Keras 2 habits that still work): must get full marks in every pointed part.
mutant: one realistic mistake: must lose points in its own part and in no other pointed part.
Problem 3 has one pointed part, 3.v (the Critic); 3.vi is an end-to-end check, not judged here.
"""
from dev.gate import without_comments


INIT = "Problem_3/A2C.py:Critic.__init__"
TD = "Problem_3/A2C.py:Critic.td_error_and_loss"

# the reference's value network, for the cases that change only the TD error and loss
ACTOR_LIKE_NN = '''
self.nn = tf.keras.Sequential([
    tf.keras.Input(shape=(state_dim,)),
    tf.keras.layers.Dense(128, activation="relu",
                          kernel_initializer=tf.keras.initializers.RandomNormal(0., .1),
                          bias_initializer=tf.keras.initializers.Constant(.1)),
    tf.keras.layers.Dense(1),
])
'''

CASES = [
    # ---- variants: the TD error and the loss -----------------------------------------------------
    dict(id="p3-v-keras-mse", kind="variant", part="3.v", regions={TD: '''
value = self.nn(state)
target = reward + GAMMA * tf.stop_gradient(self.nn(state_next))
td_error = target - value
loss = tf.keras.losses.MSE(target, value)
'''}, why="tf.keras.losses.MSE(y, V(s)): a loss of shape (batch,), summed by the tape"),
    dict(id="p3-v-reduce-mean-pow", kind="variant", part="3.v", regions={TD: '''
td_error = reward + GAMMA * tf.stop_gradient(self.nn(state_next)) - self.nn(state)
loss = tf.reduce_mean(td_error ** 2)
'''}, why="reduce_mean(td ** 2) in two lines"),
    dict(id="p3-v-half-squared", kind="variant", part="3.v", regions={TD: '''
v_s = self.nn(state)
v_s_next = tf.stop_gradient(self.nn(state_next))
td_error = reward + GAMMA * v_s_next - v_s
loss = 0.5 * tf.reduce_mean(tf.square(td_error))
'''}, why="0.5 * mean squared TD error (the textbook's one half)"),
    dict(id="p3-v-sum-squared-mse-object", kind="variant", part="3.v", regions={TD: '''
labels = tf.stop_gradient(reward + GAMMA * self.nn(state_next))  # Eq. (15): y_t
predictions = self.nn(state)
td_error = labels - predictions
loss = tf.keras.losses.MeanSquaredError(reduction="sum")(labels, predictions)
'''}, why="labels y_t under stop_gradient, a MeanSquaredError object summing over the batch"),
    dict(id="p3-v-keras-ops", kind="variant", part="3.v", regions={TD: '''
from keras import ops
value_next = ops.stop_gradient(self.nn(state_next))
td_error = ops.add(reward, ops.subtract(ops.multiply(GAMMA, value_next), self.nn(state)))
loss = ops.mean(ops.square(td_error))
'''}, why="keras.ops instead of tf (Keras 3 style)"),
    # ---- variants: the value network ----------------------------------------------------------
    dict(id="p3-v-functional-critic", kind="variant", part="3.v", regions={INIT: '''
inputs = tf.keras.Input(shape=(state_dim,), name="critic_state_input")
hidden = tf.keras.layers.Dense(128, activation="relu")(inputs)
value = tf.keras.layers.Dense(1, name="critic_value")(hidden)
self.nn = tf.keras.Model(inputs=inputs, outputs=value)
'''}, why="a functional Model with Keras' default initialisers instead of a Sequential"),
    dict(id="p3-v-64-hidden-units", kind="variant", part="3.v", regions={INIT: '''
self.nn = tf.keras.Sequential()
self.nn.add(tf.keras.Input(shape=(state_dim,)))
self.nn.add(tf.keras.layers.Dense(64, activation=tf.nn.relu))
self.nn.add(tf.keras.layers.Dense(1, activation=None))
'''}, why="64 hidden units, built with Sequential.add"),
    dict(id="p3-v-two-hidden-layers-input-shape", kind="variant", part="3.v", regions={INIT: '''
self.nn = tf.keras.Sequential([
    tf.keras.layers.Dense(64, activation="relu", input_shape=(state_dim,)),
    tf.keras.layers.Dense(64, activation="relu"),
    tf.keras.layers.Dense(1),
])
'''}, why="two hidden layers; Keras 2's input_shape= on the first layer (still accepted, with a warning)"),
    dict(id="p3-v-actor-copy-init", kind="variant", part="3.v", regions={INIT: '''
init = dict(kernel_initializer=tf.keras.initializers.RandomNormal(0., .1),
            bias_initializer=tf.keras.initializers.Constant(.1))
self.nn = tf.keras.Sequential([
    tf.keras.Input(shape=(state_dim,), name="critic_state_input"),
    tf.keras.layers.Dense(128, activation="relu", **init),
    tf.keras.layers.Dense(1, **init, name="critic_outputs"),
], name="critic")
'''}, why="the actor's network copied, N(0, 0.1) weights and 0.1 biases in both layers"),
    dict(id="p3-v-own-train-step", kind="variant", part="3.v", regions={INIT: ACTOR_LIKE_NN + '''
def train_step(state, reward, state_next):
    # V(s') computed outside the tape: a fixed label, no gradient through it
    value_next = self.nn(state_next)
    with tf.GradientTape() as tape:
        td_error = reward + GAMMA * value_next - self.nn(state)
        loss = tf.reduce_mean(tf.square(td_error))
    grads = tape.gradient(loss, self.nn.trainable_variables)
    self.optimizer.apply_gradients(zip(grads, self.nn.trainable_variables))
    return td_error.numpy()

self.train_step = train_step  # the handout allows modifying train_step
'''}, why="an eager train_step of its own that computes V(s') outside the tape"),

    # ---- mutants ------------------------------------------------------------------------------
    dict(id="p3-v-no-stop-gradient", kind="mutant", part="3.v", regions={TD: '''
td_error = reward + GAMMA * self.nn(state_next) - self.nn(state)
loss = tf.reduce_mean(tf.square(td_error))
'''}, why="V(s') not a fixed label: the gradient also flows through the target"),
    dict(id="p3-v-wrong-sign", kind="mutant", part="3.v", regions={TD: '''
value_next = tf.stop_gradient(self.nn(state_next))
td_error = self.nn(state) - reward - GAMMA * value_next
loss = tf.reduce_mean(tf.square(td_error))
'''}, why="td = V(s) - r - GAMMA V(s'): the sign the actor's step depends on is flipped"),
    dict(id="p3-v-gamma-missing", kind="mutant", part="3.v", regions={TD: '''
value_next = tf.stop_gradient(self.nn(state_next))
td_error = reward + value_next - self.nn(state)
loss = tf.reduce_mean(tf.square(td_error))
'''}, why="GAMMA left out of the TD error"),
    dict(id="p3-v-loss-not-squared", kind="mutant", part="3.v", regions={TD: '''
value_next = tf.stop_gradient(self.nn(state_next))
td_error = reward + GAMMA * value_next - self.nn(state)
loss = tf.reduce_mean(td_error)
'''}, why="loss = mean(td), not squared"),
    dict(id="p3-v-two-outputs", kind="mutant", part="3.v", regions={INIT: '''
self.nn = tf.keras.Sequential([
    tf.keras.Input(shape=(state_dim,)),
    tf.keras.layers.Dense(128, activation="relu"),
    tf.keras.layers.Dense(2),
])
'''}, why="the actor copied without changing its output size: 2 values per state"),
    dict(id="p3-v-broadcast-batch-by-batch", kind="mutant", part="3.v", regions={TD: '''
value = tf.squeeze(self.nn(state), axis=1)
value_next = tf.squeeze(tf.stop_gradient(self.nn(state_next)), axis=1)
td_error = reward + GAMMA * value_next - value
loss = tf.reduce_mean(tf.square(td_error))
'''}, why="values squeezed to (batch,) with rewards (batch, 1): td broadcasts to (batch, batch)"),
    dict(id="p3-v-reward-ignored", kind="mutant", part="3.v", regions={TD: '''
td_error = GAMMA * tf.stop_gradient(self.nn(state_next)) - self.nn(state)
loss = tf.reduce_mean(tf.square(td_error))
'''}, why="the reward left out of the TD error"),
    dict(id="p3-v-states-swapped", kind="mutant", part="3.v", regions={TD: '''
td_error = reward + GAMMA * tf.stop_gradient(self.nn(state)) - self.nn(state_next)
loss = tf.reduce_mean(tf.square(td_error))
'''}, why="s and s' swapped in the TD error"),
    dict(id="p3-v-gamma-on-value", kind="mutant", part="3.v", regions={TD: '''
td_error = reward + tf.stop_gradient(self.nn(state_next)) - GAMMA * self.nn(state)
loss = tf.reduce_mean(tf.square(td_error))
'''}, why="GAMMA multiplies V(s) instead of V(s')"),
    dict(id="p3-v-sigmoid-output", kind="mutant", part="3.v", regions={INIT: '''
self.nn = tf.keras.Sequential([
    tf.keras.Input(shape=(state_dim,)),
    tf.keras.layers.Dense(128, activation="relu"),
    tf.keras.layers.Dense(1, activation="sigmoid"),
])
'''}, why="a sigmoid on the value output: V(s) cannot leave (0, 1)"),
    dict(id="p3-v-square-of-mean", kind="mutant", part="3.v", regions={TD: '''
td_error = reward + GAMMA * tf.stop_gradient(self.nn(state_next)) - self.nn(state)
loss = tf.square(tf.reduce_mean(td_error))
'''}, why="the square of the mean TD error instead of the mean of the squares"),
]


# Students delete the hint comments (the part label with them) when they write their code: the
# same cases with every region's comments deleted must get the same verdicts.
CASES += [
    dict(id="p3-reference-no-comments", kind="variant", ci=True, part="3.v", regions={}, comments="none",
         why="the reference with every region's comments deleted"),
    without_comments(CASES, "p3-v-wrong-sign"),
]
