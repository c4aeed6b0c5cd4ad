"""Mutation / variant gate cases of Problem 1 (see dev/gate.py).

variant: different but valid code (the ways real students' solutions differ, real-student
style, Keras 2 habits that still work): must get full marks in every pointed part.
mutant: one realistic mistake: must lose points in its own part and in no other pointed part.
A region key is "FILE:WHERE" (Region.where); the svm() params region holds dict entries.
"""
from dev.gate import without_comments

F = "Problem_1/svm_tf.py"
CALL, LOSS, PARAMS = F + ":SVM.call", F + ":loss", F + ":svm"
TRAIN, EVAL = F + ":svm.train_step", F + ":svm.eval_step"
CIRCLE, INNER, HOGDATA = F + ":circle_phi", F + ":inner_circle_phi", F + ":get_hog_data"

# A loss with one value per sample (keras hinge) and steps that let the tape sum it: the step
# is then batch-size times larger, so the student tunes lr down (sweep: 0.0005-0.01 all train).
SUMMED_TRAIN = '''
with tf.GradientTape() as tape:
    y_est = model(x, is_prediction=False)
    current_loss = loss(y_est, y, model.W, params["lam"])
grads = tape.gradient(current_loss, model.trainable_variables)
optimizer.apply_gradients(zip(grads, model.trainable_variables))
y_pred = model(x, is_prediction=True)
'''
SUMMED_EVAL = '''
y_est = model(x, is_prediction=False)
current_loss = loss(y_est, y, model.W, params["lam"])
y_pred = model(x, is_prediction=True)
'''

def hog_split(images="np.concatenate([pos, neg], axis=0)",
              labels="np.concatenate([np.ones((len(pos), 1)), -np.ones((len(neg), 1))], axis=0)"):
    """A get_hog_data region in the reference's shape with the images or the labels changed."""
    return f'''
def split(name):
    pos, neg = data[name + "_pos"], data[name + "_neg"]
    features = np.asarray(hog_descriptor({images}))
    labels = {labels}
    return features, labels

x_train, y_train = split("train")
x_eval, y_eval = split("eval")
x_pred, y_true = split("test")
'''


CASES = [
    # ---- 1.ii variants ---------------------------------------------------------------------
    dict(id="p1-call-flat-n", kind="variant", part="1.ii", regions={CALL: '''
y_est = tf.reshape(tf.matmul(x, self.W) - self.b, [-1])
if is_prediction:
    y_est = tf.where(y_est >= 0, 1.0, -1.0)
''', LOSS: '''
margins = tf.reshape(y, [-1]) * tf.reshape(y_est, [-1])
total_loss = tf.reduce_mean(tf.maximum(0.0, 1.0 - margins)) + lam * tf.reduce_sum(W ** 2)
'''}, why="call returns shape (n,), with a loss that flattens its inputs to match"),
    dict(id="p1-call-tf-sign", kind="variant", part="1.ii", regions={CALL: '''
y_est = tf.matmul(x, self.W) - self.b
if is_prediction:
    return tf.sign(y_est)
'''}, why="prediction via tf.sign (0 only exactly on the hyperplane), returning early"),
    dict(id="p1-call-where-ones-like", kind="variant", part="1.ii", regions={CALL: '''
y_est = tf.subtract(tf.linalg.matmul(x, self.W), self.b)
if is_prediction:
    y_est = tf.where(tf.greater_equal(y_est, 0), tf.ones_like(y_est), -tf.ones_like(y_est))
'''}, why="tf.where with ones_like, tf.subtract / tf.linalg.matmul"),
    dict(id="p1-loss-keras-hinge-summed", kind="variant", part="1.ii", regions={
        LOSS: "total_loss = tf.keras.losses.hinge(y, y_est) + lam * tf.reduce_sum(tf.square(W))",
        PARAMS: "'lr': 0.005,\n'lam': 1e-3,",
        TRAIN: SUMMED_TRAIN, EVAL: SUMMED_EVAL,
    }, why="per-sample loss vector (keras hinge) summed by the tape, with its own tuned lr"),
    dict(id="p1-loss-keras-hinge-averaged", kind="variant", part="1.ii", regions={
        LOSS: "total_loss = tf.keras.losses.hinge(y, y_est) + lam * tf.norm(W) ** 2",
    }, why="per-sample loss vector (keras hinge, tf.norm squared), averaged by train_step"),
    dict(id="p1-loss-half-lam-relu", kind="variant", part="1.ii", regions={LOSS: '''
hinge_loss = tf.reduce_mean(tf.nn.relu(1 - y * y_est))
total_loss = hinge_loss + 0.5 * lam * tf.reduce_sum(tf.square(W))
'''}, why="0.5 * lam convention, relu for max(0, .)"),
    dict(id="p1-params-small-lr", kind="variant", part="1.ii", regions={PARAMS: "'lr': 0.05,\n'lam': 1e-4,"},
         why="another sane choice: lr 0.05, lam 1e-4"),
    dict(id="p1-params-large-lr", kind="variant", part="1.ii", regions={PARAMS: "'lr': 0.5,\n'lam': 1e-2,"},
         why="another sane choice: lr 0.5, lam 1e-2"),
    dict(id="p1-train-step-explicit-vars", kind="variant", part="1.ii", regions={TRAIN: '''
with tf.GradientTape() as tape:
    current_loss = tf.reduce_mean(loss(model(x, is_prediction=False), y, model.W, params['lam']))
variables = [model.W, model.b]
gradients = tape.gradient(current_loss, variables)
optimizer.apply_gradients(zip(gradients, variables))
y_pred = model(x)
'''}, why="gradients w.r.t. [model.W, model.b] listed by hand; prediction by the default call"),

    # ---- 1.ii mutants ----------------------------------------------------------------------
    dict(id="p1-loss-no-lam", kind="mutant", part="1.ii", regions={
        LOSS: "total_loss = tf.reduce_mean(tf.maximum(0.0, 1.0 - y * y_est))"},
         why="no regulariser: the lam * ||W||^2 term is missing"),
    dict(id="p1-call-plus-b", kind="mutant", part="1.ii", regions={CALL: '''
y_est = tf.matmul(x, self.W) + self.b
if is_prediction:
    y_est = tf.where(y_est >= 0.0, 1.0, -1.0)
'''}, why="sign of b flipped: xW + b"),
    dict(id="p1-loss-no-max", kind="mutant", part="1.ii", regions={
        LOSS: "total_loss = tf.reduce_mean(1.0 - y * y_est) + lam * tf.reduce_sum(tf.square(W))"},
         why="hinge without max(0, .): points beyond the margin earn negative loss"),
    dict(id="p1-call-labels-01", kind="mutant", part="1.ii", regions={CALL: '''
y_est = tf.matmul(x, self.W) - self.b
if is_prediction:
    y_est = tf.where(y_est >= 0.0, 1.0, 0.0)
'''}, why="predicted labels in {0, 1} instead of {-1, +1}"),
    dict(id="p1-loss-mean-of-W", kind="mutant", part="1.ii", regions={
        LOSS: "total_loss = tf.reduce_mean(tf.maximum(0.0, 1.0 - y * y_est)) + lam * tf.reduce_mean(W)"},
         why="regulariser is the mean of W, not its squared norm"),
    dict(id="p1-train-step-no-apply", kind="mutant", part="1.ii", regions={TRAIN: '''
with tf.GradientTape() as tape:
    y_est = model(x, is_prediction=False)
    current_loss = tf.reduce_mean(loss(y_est, y, model.W, params["lam"]))
grads = tape.gradient(current_loss, model.trainable_variables)
y_pred = model(x, is_prediction=True)
'''}, why="train_step computes gradients but never takes the optimizer step"),
    dict(id="p1-eval-step-decision-values", kind="mutant", part="1.ii", regions={EVAL: '''
y_est = model(x, is_prediction=False)
current_loss = tf.reduce_mean(loss(y_est, y, model.W, params["lam"]))
y_pred = y_est
'''}, why="eval_step reports the decision values as predicted labels (validation accuracy wrong)"),
    dict(id="p1-eval-step-updates-train-metrics", kind="mutant", part="1.ii", regions={EVAL: '''
y_est = model(x, is_prediction=False)
current_loss = tf.reduce_mean(loss(y_est, y, model.W, params["lam"]))
y_pred = model(x, is_prediction=True)
train_loss.update_state(current_loss)
train_accuracy.update_state(tf.reshape(y, [-1]), tf.reshape(y_pred, [-1]))
'''}, why="eval_step also updates the training metrics (printed training accuracy mixes in eval)"),
    dict(id="p1-train-step-w-only", kind="mutant", part="1.ii", regions={TRAIN: '''
with tf.GradientTape() as tape:
    y_est = model(x, is_prediction=False)
    current_loss = tf.reduce_mean(loss(y_est, y, model.W, params["lam"]))
grads = tape.gradient(current_loss, [model.W])
optimizer.apply_gradients(zip(grads, [model.W]))
y_pred = model(x, is_prediction=True)
'''}, why="the step trains W only: b stays 0 (data centred on the origin hide it)"),
    dict(id="p1-call-b-stop-gradient", kind="mutant", part="1.ii", regions={CALL: '''
y_est = tf.matmul(x, self.W) - tf.stop_gradient(self.b)
if is_prediction:
    y_est = tf.where(y_est >= 0.0, 1.0, -1.0)
'''}, why="b behind stop_gradient: no gradient reaches it, so b is never learned"),
    dict(id="p1-call-flat-n-column-loss", kind="mutant", part="1.ii", regions={CALL: '''
y_est = tf.reshape(tf.matmul(x, self.W) - self.b, [-1])
if is_prediction:
    y_est = tf.where(y_est >= 0, 1.0, -1.0)
'''}, why="call returns shape (n,) while the loss takes (n, 1): y * y_est broadcasts to (n, n)"),
    dict(id="p1-params-lr-100", kind="mutant", part="1.ii", regions={PARAMS: "'lr': 100,\n'lam': 5e-3,"},
         why="learning rate 100: the regulariser's step wipes W out every batch"),

    # ---- 1.vi variants and mutants ---------------------------------------------------------
    dict(id="p1-circle-product-only", kind="variant", part="1.vi", regions={
        CIRCLE: "phi = (x[:, 0] * x[:, 1]).reshape(-1, 1)"},
         why="circle: only x1 * x2 (original columns dropped), float64 numpy"),
    dict(id="p1-circle-tensor", kind="variant", part="1.vi", regions={CIRCLE: '''
x = tf.convert_to_tensor(x, dtype=tf.float32)
phi = tf.concat([x, tf.expand_dims(x[:, 0] * x[:, 1], 1)], axis=1)
'''}, why="circle: [x1, x2, x1*x2] as a tf.Tensor"),
    dict(id="p1-inner-radius-only", kind="variant", part="1.vi", regions={
        INNER: "phi = np.sum(x ** 2, axis=1, keepdims=True)"},
         why="inner circle: only x1^2 + x2^2"),
    dict(id="p1-inner-squares-tensor", kind="variant", part="1.vi", regions={
        INNER: "phi = tf.concat([x, tf.square(x)], axis=1)"},
         why="inner circle: [x1, x2, x1^2, x2^2] as a tf.Tensor (float64 input)"),
    dict(id="p1-circle-identity", kind="mutant", part="1.vi", regions={
        CIRCLE: "phi = np.asarray(x, dtype=np.float32)"},
         why="circle_phi left as the identity: XOR pattern not separable"),
    dict(id="p1-inner-product-feature", kind="mutant", part="1.vi", regions={
        INNER: "phi = np.c_[x, x[:, 0] * x[:, 1]].astype(np.float32)"},
         why="inner_circle_phi uses the circle's x1*x2 instead of the radius"),

    # ---- 1.viii variants and mutants -------------------------------------------------------
    dict(id="p1-hog-scaled-01", kind="variant", part="1.viii",
         regions={HOGDATA: hog_split(images="np.concatenate([pos, neg], axis=0).astype(np.float32) / 255.0")},
         why="images scaled to [0, 1] first: HOG's normalisation makes the descriptors the same"),
    dict(id="p1-hog-labels-flat", kind="variant", part="1.viii",
         regions={HOGDATA: hog_split(labels="np.concatenate([np.ones(len(pos)), -np.ones(len(neg))])")},
         why="labels of shape (n,): the given svm() reshapes them to (n, 1)"),
    dict(id="p1-hog-grey-images", kind="mutant", part="1.viii", regions={HOGDATA: hog_split(
        images="np.concatenate([pos, neg], axis=0).astype(np.float32).mean(axis=-1, keepdims=True)")},
         why="HOG of the grey images: not the colour HOG the handout asks for (the scale tolerance must not let it through)"),
    dict(id="p1-hog-vstack-float32", kind="variant", part="1.viii", regions={HOGDATA: '''
out = []
for name in ("train", "eval", "test"):
    pos, neg = data[name + "_pos"], data[name + "_neg"]
    x = np.vstack([pos, neg])
    y = np.vstack([np.ones((len(pos), 1), np.float32), -np.ones((len(neg), 1), np.float32)])
    out.append((hog_descriptor(x).numpy(), y))
(x_train, y_train), (x_eval, y_eval), (x_pred, y_true) = out
'''}, why="np.vstack, float32 labels, a loop over the splits"),
    dict(id="p1-hog-one-call", kind="variant", part="1.viii", regions={HOGDATA: '''
keys = ["train_pos", "train_neg", "eval_pos", "eval_neg", "test_pos", "test_neg"]
sizes = np.cumsum([0] + [len(data[k]) for k in keys])
feats = np.asarray(hog_descriptor(np.concatenate([data[k] for k in keys])))
part = {k: feats[sizes[i]:sizes[i + 1]] for i, k in enumerate(keys)}
lab = lambda p, n: np.r_[np.ones(len(data[p])), -np.ones(len(data[n]))][:, None]
x_train, y_train = np.r_[part["train_pos"], part["train_neg"]], lab("train_pos", "train_neg")
x_eval, y_eval = np.r_[part["eval_pos"], part["eval_neg"]], lab("eval_pos", "eval_neg")
x_pred, y_true = np.r_[part["test_pos"], part["test_neg"]], lab("test_pos", "test_neg")
'''}, why="one HOG call for all six arrays, then sliced; float64 labels"),
    dict(id="p1-hog-negatives-plus-one", kind="mutant", part="1.viii", regions={HOGDATA: '''
def split(name):
    pos, neg = data[name + "_pos"], data[name + "_neg"]
    features = np.asarray(hog_descriptor(np.concatenate([pos, neg], axis=0)))
    return features, np.ones((len(pos) + len(neg), 1))

x_train, y_train = split("train")
x_eval, y_eval = split("eval")
x_pred, y_true = split("test")
'''}, why="negatives labelled +1 too"),
    dict(id="p1-hog-labels-01", kind="mutant", part="1.viii", regions={HOGDATA: '''
def split(name):
    pos, neg = data[name + "_pos"], data[name + "_neg"]
    features = np.asarray(hog_descriptor(np.concatenate([pos, neg], axis=0)))
    return features, np.r_[np.ones(len(pos)), np.zeros(len(neg))].reshape(-1, 1)

x_train, y_train = split("train")
x_eval, y_eval = split("eval")
x_pred, y_true = split("test")
'''}, why="labels in {0, 1}: negatives labelled 0"),
    dict(id="p1-hog-swapped-eval-test", kind="mutant", part="1.viii", regions={HOGDATA: '''
def split(name):
    pos, neg = data[name + "_pos"], data[name + "_neg"]
    features = np.asarray(hog_descriptor(np.concatenate([pos, neg], axis=0)))
    labels = np.concatenate([np.ones((len(pos), 1)), -np.ones((len(neg), 1))], axis=0)
    return features, labels

x_train, y_train = split("train")
x_eval, y_eval = split("test")
x_pred, y_true = split("eval")
'''}, why="eval and test splits swapped"),
    dict(id="p1-hog-wrong-split-features", kind="mutant", part="1.viii", regions={HOGDATA: '''
def images(name):
    return np.concatenate([data[name + "_pos"], data[name + "_neg"]], axis=0)

def labels(name):
    return np.r_[np.ones(len(data[name + "_pos"])), -np.ones(len(data[name + "_neg"]))].reshape(-1, 1)

x_train, y_train = np.asarray(hog_descriptor(images("train"))), labels("train")
x_eval, y_eval = np.asarray(hog_descriptor(images("eval"))), labels("eval")
x_pred, y_true = np.asarray(hog_descriptor(images("eval"))), labels("test")
'''}, why="test features computed from the eval images (copy-paste slip)"),
]


# Students delete the hint comments (the part label with them) when they write their code: the
# same cases with every region's comments deleted must get the same verdicts.
CASES += [
    dict(id="p1-reference-no-comments", kind="variant", ci=True, part="1.ii", regions={}, comments="none",
         why="the reference with every region's comments deleted"),
    without_comments(CASES, "p1-loss-no-lam"),
    without_comments(CASES, "p1-circle-identity"),
    without_comments(CASES, "p1-hog-labels-01"),
]
