"""Mutation / variant gate cases of Problem 2 (see dev/gate.py).

variant: different but valid code (the ways real students' solutions differ, real-student
style, Keras 2 habits that still work): must get full marks in every pointed part.
mutant: one realistic mistake: must lose points in its own part and in no other pointed part.
A region key is "FILE:WHERE" (Region.where); retrain.py's two regions of retrain() add "@PART".
"""
from dev.gate import without_comments


R = "Problem_2/retrain.py"
BOTTLENECK = R + ":get_bottleneck_dataset"
CLASSIFIER = R + ":retrain@2.ii"
FULL = R + ":retrain@2.iii"
CLASSIFY = "Problem_2/classify.py:classify"
BRUTE = "Problem_2/detect.py:compute_brute_force_classification"
CONV = "Problem_2/detect.py:compute_convolutional_KxK_classification"
SALIENCY = "Problem_2/detect.py:compute_and_plot_saliency"

CASES = [
    # ---- 2.i get_bottleneck_dataset -----------------------------------------------------------
    dict(id="p2-i-indexing-predict", kind="variant", part="2.i", regions={BOTTLENECK: '''
images, labels = train_img_gen[i]
bottleneck_x_l.append(model.predict(images, verbose=0))
bottleneck_y_l.append(labels)
'''}, why="batch i by indexing the generator (a Sequence), model.predict"),
    dict(id="p2-i-keras2-next-call", kind="variant", part="2.i", regions={BOTTLENECK: '''
x, y = train_img_gen.next()
bottleneck_x_l.append(model(x).numpy())
bottleneck_y_l.append(y)
'''}, why="Keras 2's gen.next() and calling the model eagerly"),
    dict(id="p2-i-training-mode", kind="mutant", part="2.i", regions={BOTTLENECK: '''
images, labels = next(train_img_gen)
bottleneck_x_l.append(model(images, training=True).numpy())
bottleneck_y_l.append(labels)
'''}, why="the base called in training mode: batch statistics and dropout change every feature"),
    dict(id="p2-i-next-twice", kind="mutant", part="2.i", regions={BOTTLENECK: '''
bottleneck_x_l.append(model.predict_on_batch(next(train_img_gen)[0]))
bottleneck_y_l.append(next(train_img_gen)[1])
'''}, why="next() called twice per batch: images and labels of different batches (shuffled labels)"),

    # ---- 2.ii the linear classifier, loss and metric -------------------------------------------
    dict(id="p2-ii-softmax-in-dense", kind="variant", part="2.ii", regions={CLASSIFIER: '''
bottleneck_x, bottleneck_y = next(iter(bottleneck_train_ds))
retrain_input = keras.Input(shape=(bottleneck_x.shape[0],))
retrain_layer = keras.layers.Dense(len(LABELS), activation="softmax", name="classifier")
retrain_model = keras.Model(retrain_input, retrain_layer(retrain_input))
loss = "categorical_crossentropy"
metric = "accuracy"
''', FULL: '''
model = keras.Sequential([base_model, retrain_model])
'''}, why="softmax inside the classifier Dense, string loss and metric, Sequential([base, retrain_model])"),
    dict(id="p2-ii-logits-from-logits", kind="variant", part="2.ii", regions={CLASSIFIER: '''
bottleneck_x, bottleneck_y = next(iter(bottleneck_train_ds))
retrain_input = keras.Input(shape=bottleneck_x.shape)
retrain_layer = keras.layers.Dense(bottleneck_y.shape[0], name="classifier")
retrain_activation = keras.layers.Activation("linear")
retrain_model = keras.Model(inputs=retrain_input, outputs=retrain_layer(retrain_input))
loss = keras.losses.CategoricalCrossentropy(from_logits=True)
metric = keras.metrics.CategoricalAccuracy()
''', FULL: '''
model = keras.Sequential([base_model, retrain_layer])
'''}, why="a logits model trained with from_logits=True (SPEC: the model outputs logits)"),
    dict(id="p2-ii-keras2-habits-2048", kind="variant", part="2.ii", regions={CLASSIFIER: '''
bottleneck_x, bottleneck_y = next(iter(bottleneck_train_ds))
bottleneck_size = bottleneck_x.get_shape().as_list()[0]  # an eager tensor: still works
retrain_input = tf.keras.Input(shape=(2048,))
retrain_layer = tf.keras.layers.Dense(3, name="classifier")
retrain_activation = tf.keras.layers.Activation("softmax")
retrain_model = tf.keras.Model(retrain_input, retrain_activation(retrain_layer(retrain_input)))
loss = tf.keras.losses.categorical_crossentropy
metric = tf.keras.metrics.categorical_accuracy
'''}, why="tf.keras spellings, get_shape().as_list() on an eager tensor, bottleneck size 2048 hard-coded"),
    dict(id="p2-ii-softmax-from-logits", kind="mutant", part="2.ii", regions={CLASSIFIER: '''
bottleneck_x, bottleneck_y = next(iter(bottleneck_train_ds))
retrain_input = keras.Input(shape=bottleneck_x.shape)
retrain_layer = keras.layers.Dense(bottleneck_y.shape[-1], name="classifier")
retrain_activation = keras.layers.Softmax()
retrain_model = keras.Model(retrain_input, retrain_activation(retrain_layer(retrain_input)))
loss = keras.losses.CategoricalCrossentropy(from_logits=True)
metric = keras.metrics.CategoricalAccuracy()
'''}, why="softmax output trained with a from_logits=True loss (the loss contradicts the output)"),
    dict(id="p2-ii-binary-crossentropy", kind="mutant", part="2.ii", regions={CLASSIFIER: '''
bottleneck_x, bottleneck_y = next(iter(bottleneck_train_ds))
retrain_input = keras.Input(shape=bottleneck_x.shape)
retrain_layer = keras.layers.Dense(bottleneck_y.shape[-1], name="classifier")
retrain_activation = keras.layers.Softmax()
retrain_model = keras.Model(retrain_input, retrain_activation(retrain_layer(retrain_input)))
loss = keras.losses.BinaryCrossentropy()
metric = keras.metrics.BinaryAccuracy()
'''}, why="binary cross-entropy and binary accuracy on three exclusive classes"),
    dict(id="p2-ii-no-softmax", kind="mutant", part="2.ii", regions={CLASSIFIER: '''
bottleneck_x, bottleneck_y = next(iter(bottleneck_train_ds))
retrain_input = keras.Input(shape=bottleneck_x.shape)
retrain_layer = keras.layers.Dense(bottleneck_y.shape[-1], name="classifier")
retrain_activation = keras.layers.Activation("linear")
retrain_model = keras.Model(retrain_input, retrain_layer(retrain_input))
loss = keras.losses.CategoricalCrossentropy()
metric = keras.metrics.CategoricalAccuracy()
'''}, why="no softmax: scores fed to a loss that expects probabilities"),
    dict(id="p2-ii-two-classes", kind="mutant", part="2.ii", regions={CLASSIFIER: '''
bottleneck_x, bottleneck_y = next(iter(bottleneck_train_ds))
retrain_input = keras.Input(shape=bottleneck_x.shape)
retrain_layer = keras.layers.Dense(2, name="classifier")
retrain_activation = keras.layers.Softmax()
retrain_model = keras.Model(retrain_input, retrain_activation(retrain_layer(retrain_input)))
loss = keras.losses.CategoricalCrossentropy()
metric = keras.metrics.CategoricalAccuracy()
'''}, why="wrong number of classes (cat vs dog only)"),

    # ---- 2.iii the full model ------------------------------------------------------------------
    dict(id="p2-iii-sequential-add", kind="variant", part="2.iii", regions={FULL: '''
model = tf.keras.Sequential()
model.add(base_model)
model.add(retrain_layer)
model.add(retrain_activation)
'''}, why="Keras 2 style: an empty tf.keras.Sequential and model.add"),
    dict(id="p2-iii-retrain-model", kind="variant", part="2.iii", regions={FULL: '''
model = keras.Sequential([base_model, retrain_model])
'''}, why="Sequential([base, retrain_model]) (get_layer('classifier') fails at the top level)"),
    dict(id="p2-iii-no-activation", kind="mutant", part="2.iii", regions={FULL: '''
model = keras.Sequential([base_model, retrain_layer])
'''}, why="the full model drops the classifier's softmax: scores where the classifier gives probabilities"),
    dict(id="p2-iii-fresh-dense", kind="mutant", part="2.iii", regions={FULL: '''
model = keras.Sequential([base_model, keras.layers.Dense(3, name="classifier"),
                          keras.layers.Softmax()])
'''}, why="a new, untrained Dense instead of the trained classifier"),
    dict(id="p2-iii-build-img-shape", kind="variant", part="2.iii", regions={FULL: '''
model = keras.Sequential([base_model, retrain_layer, retrain_activation])
model.build((None,) + IMG_SHAPE)
'''}, why="builds the full model on IMG_SHAPE, a module-level name of the original retrain.py"),

    # ---- 2.iii with the student's own names from 2.ii (the reference's 2.ii lacks them) ---------
    dict(id="p2-iii-own-activation-name", kind="variant", part="2.iii", regions={CLASSIFIER: '''
bottleneck_x, bottleneck_y = next(iter(bottleneck_train_ds))
retrain_input = keras.Input(shape=bottleneck_x.shape)
retrain_layer = keras.layers.Dense(bottleneck_y.shape[-1], name="classifier")
activation_layer = keras.layers.Softmax()
retrain_model = keras.Model(retrain_input, activation_layer(retrain_layer(retrain_input)))
loss = keras.losses.CategoricalCrossentropy()
metric = keras.metrics.CategoricalAccuracy()
''', FULL: '''
model = keras.Sequential([base_model, retrain_layer, activation_layer])
'''}, why="a real student's: 2.ii names the softmax activation_layer (the handout: retrain_activation) "
       "and 2.iii uses that name; 2.iii is graded with the student's own 2.ii"),
    dict(id="p2-ii-own-activation-name-wrong-loss", kind="mutant", part="2.ii", regions={CLASSIFIER: '''
bottleneck_x, bottleneck_y = next(iter(bottleneck_train_ds))
retrain_input = keras.Input(shape=bottleneck_x.shape)
retrain_layer = keras.layers.Dense(bottleneck_y.shape[-1], name="classifier")
activation_layer = keras.layers.Softmax()
retrain_model = keras.Model(retrain_input, activation_layer(retrain_layer(retrain_input)))
loss = keras.losses.CategoricalCrossentropy(from_logits=True)
metric = keras.metrics.CategoricalAccuracy()
''', FULL: '''
model = keras.Sequential([base_model, retrain_layer, activation_layer])
'''}, why="the same with a from_logits=True loss on the softmax output: 2.ii loses its points; a TA "
       "gives 2.iii full marks, since it stacks the base, the trained classifier and its softmax "
       "correctly, whatever loss trained it (2.iii is graded with the student's own 2.ii)"),

    # ---- 2.vi classify ---------------------------------------------------------------------------
    dict(id="p2-vi-evaluate-predict", kind="variant", part="2.vi", regions={CLASSIFY: '''
loss_value, accuracy = model.evaluate(test_img_gen, verbose=0)
predicted = np.argmax(model.predict(test_img_gen, verbose=0), axis=1)
for k in np.where(predicted != test_img_gen.classes)[0]:
    print(test_img_gen.filenames[k])
num_test = test_img_gen.samples
'''}, why="model.evaluate and model.predict on the generator (needs the compiled model, a Sequence)"),
    dict(id="p2-vi-tf-indexing", kind="variant", part="2.vi", regions={CLASSIFY: '''
num_test = len(test_img_gen)  # batch_size 1: one batch per image
n_correct = 0
for k in range(num_test):
    image, label = test_img_gen[k]
    if int(tf.argmax(model(image), axis=1)[0]) == int(tf.argmax(label, axis=1)[0]):
        n_correct += 1
    else:
        print("Misclassified:", test_img_gen.filenames[k])
accuracy = tf.cast(n_correct, tf.float32) / num_test
'''}, why="tf.* calls in classify.py, gen[k], len(gen), a tensor accuracy"),
    dict(id="p2-vi-evaluate-swapped", kind="mutant", part="2.vi", regions={CLASSIFY: '''
accuracy, loss_value = model.evaluate(test_img_gen, verbose=0)
predicted = np.argmax(model.predict(test_img_gen, verbose=0), axis=1)
for k in np.where(predicted != test_img_gen.classes)[0]:
    print(test_img_gen.filenames[k])
num_test = test_img_gen.samples
'''}, why="evaluate's (loss, accuracy) unpacked in the wrong order: prints the loss as accuracy"),
    dict(id="p2-vi-prints-correct", kind="mutant", part="2.vi", regions={CLASSIFY: '''
num_test = test_img_gen.samples
correct = 0
for filename in test_img_gen.filenames:
    image, label = next(test_img_gen)
    if np.argmax(model.predict(image, verbose=0)) == np.argmax(label):
        correct += 1
        print(filename)
accuracy = correct / num_test
'''}, why="prints the correctly classified files instead of the misclassified ones"),

    # ---- 2.vii brute force -----------------------------------------------------------------------
    dict(id="p2-vii-loop-one-pixel-tensor", kind="variant", part="2.vii", regions={BRUTE: '''
H, W = raw_image.shape[:2]
h, w = H // nH, W // nW
windows = []
for i in range(nH):
    for j in range(nW):
        top, left = max(i * h - 1, 0), max(j * w - 1, 0)
        window = raw_image[top:(i + 1) * h + 1, left:(j + 1) * w + 1]
        windows.append(normalize_resize_image(window, IMG_SIZE))
probabilities = model.predict(tf.stack(windows), verbose=0)
window_predictions = tf.reshape(tf.constant(probabilities), (nH, nW, 3))
'''}, why="a loop over windows padded by 1 pixel; returns a tf.Tensor"),
    dict(id="p2-vii-whole-window-per-call", kind="variant", part="2.vii", regions={BRUTE: '''
H, W = raw_image.shape[:2]
h, w = H / nH, W / nW
window_predictions = np.zeros((nH, nW, 3))
for i in range(nH):
    for j in range(nW):
        y0, y1 = int(max(0, (i - 1) * h)), int(min(H, (i + 2) * h))
        x0, x1 = int(max(0, (j - 1) * w)), int(min(W, (j + 2) * w))
        patch = normalize_resize_image(raw_image[y0:y1, x0:x1], IMG_SIZE)
        window_predictions[i, j] = model.predict(np.expand_dims(patch, 0), verbose=0)[0]
'''}, why="padding of a whole window on each side, one model.predict per window (the original's way)"),
    dict(id="p2-vii-transposed", kind="mutant", part="2.vii", regions={BRUTE: '''
H, W = raw_image.shape[:2]
h, w = H // nH, W // nW
windows = []
for j in range(nW):
    for i in range(nH):
        window = raw_image[max(i * h - 8, 0):(i + 1) * h + 8, max(j * w - 8, 0):(j + 1) * w + 8]
        windows.append(normalize_resize_image(window, IMG_SIZE))
window_predictions = model.predict(np.stack(windows), verbose=0).reshape(nH, nW, 3)
'''}, why="windows collected column by column but reshaped row by row (grid transposed)"),
    dict(id="p2-vii-raw-pixels", kind="mutant", part="2.vii", regions={BRUTE: '''
padding = 0.25
rows, cols = np.meshgrid(np.arange(nH), np.arange(nW), indexing="ij")
rows, cols = rows.ravel(), cols.ravel()
boxes = np.stack([(rows - padding) / nH, (cols - padding) / nW,
                  (rows + 1 + padding) / nH, (cols + 1 + padding) / nW], axis=1)
boxes = np.clip(boxes, 0.0, 1.0).astype(np.float32)
windows = tf.image.crop_and_resize(raw_image[tf.newaxis].astype(np.float32), boxes,
                                   np.zeros(nH * nW, np.int32), (IMG_SIZE, IMG_SIZE))
window_predictions = model.predict(windows, verbose=0).reshape(nH, nW, -1)
'''}, why="windows resized but not normalised: raw 0-255 pixels classified (probabilities still sum to 1)"),
    dict(id="p2-vii-loop-divide-255", kind="mutant", part="2.vii", regions={BRUTE: '''
H, W = raw_image.shape[:2]
h, w = H // nH, W // nW
windows = []
for i in range(nH):
    for j in range(nW):
        window = raw_image[max(i * h - 8, 0):(i + 1) * h + 8, max(j * w - 8, 0):(j + 1) * w + 8]
        windows.append(tf.image.resize(window / 255.0, (IMG_SIZE, IMG_SIZE)))
window_predictions = model.predict(np.stack(windows), verbose=0).reshape(nH, nW, 3)
'''}, why="windows scaled to [0, 1] (/ 255) instead of normalised as the training images ([-1, 1])"),

    # ---- 2.x convolutional K x K -----------------------------------------------------------------
    dict(id="p2-x-logits-hardcoded-8x2048", kind="variant", part="2.x", regions={CONV: '''
K = 8
conv_out = conv_model(resized_patch[None])
predictionsKxK = model.get_layer("classifier")(tf.reshape(conv_out, (64, 2048)))
'''}, why="K = 8 and L = 2048 hard-coded (Inception-v3's sizes); returns the pre-softmax logits"),
    dict(id="p2-x-keras2-output-shape", kind="variant", part="2.x", regions={CONV: '''
K = conv_model.output_shape[1]  # Model.output_shape still exists in Keras 3
conv_out = conv_model.predict(np.expand_dims(resized_patch, axis=0), verbose=0)
predictionsKxK = np.reshape(conv_out, (K * K, -1))
for layer in model.layers[1:]:
    predictionsKxK = layer(predictionsKxK)
predictionsKxK = np.asarray(predictionsKxK)
'''}, why="model.output_shape, model.predict and numpy reshape"),
    dict(id="p2-x-channels-first-reshape", kind="mutant", part="2.x", regions={CONV: '''
K = conv_model.output.shape[1]
conv_out = conv_model.predict_on_batch(resized_patch[tf.newaxis])
L = conv_out.shape[-1]
regions = tf.reshape(tf.transpose(conv_out[0], (2, 0, 1)), (K * K, L))
predictionsKxK = regions
for layer in model.layers[1:]:
    predictionsKxK = layer(predictionsKxK)
'''}, why="reshape in the wrong memory order (channels first): features of different regions mixed"),
    dict(id="p2-x-transposed", kind="mutant", part="2.x", regions={CONV: '''
K = conv_model.output.shape[1]
conv_out = conv_model.predict_on_batch(resized_patch[tf.newaxis])
regions = tf.reshape(tf.transpose(conv_out[0], (1, 0, 2)), (K * K, -1))
predictionsKxK = regions
for layer in model.layers[1:]:
    predictionsKxK = layer(predictionsKxK)
'''}, why="rows and columns of the region grid swapped"),
    dict(id="p2-x-layers-1-logits", kind="variant", part="2.x", regions={CONV: '''
K = conv_model.output.shape[1]
conv_out = conv_model.predict_on_batch(resized_patch[tf.newaxis])
predictionsKxK = model.layers[1](tf.reshape(conv_out, (K * K, -1)))
'''}, why="model.layers[1] only: the classifier's scores without the softmax (SPEC: probabilities or "
          "pre-softmax logits are both correct)"),
    dict(id="p2-x-softmax-over-regions", kind="mutant", part="2.x", regions={CONV: '''
K = conv_model.output.shape[1]
conv_out = conv_model.predict_on_batch(resized_patch[tf.newaxis])
scores = model.get_layer("classifier")(tf.reshape(conv_out, (K * K, -1)))
predictionsKxK = tf.nn.softmax(scores, axis=0)
'''}, why="softmax over the K*K regions (axis 0) instead of over the classes"),
    dict(id="p2-x-softmax-flattened", kind="mutant", part="2.x", regions={CONV: '''
K = conv_model.output.shape[1]
conv_out = conv_model.predict_on_batch(resized_patch[tf.newaxis])
scores = model.get_layer("classifier")(tf.reshape(conv_out, (K * K, -1)))
predictionsKxK = tf.reshape(tf.nn.softmax(tf.reshape(scores, [-1])), (K * K, -1))
'''}, why="one softmax over all K*K*3 scores: the whole map sums to 1, no region's row does"),
    dict(id="p2-x-raw-pixels", kind="mutant", part="2.x", regions={CONV: '''
K = conv_model.output.shape[1]
image = tf.image.resize(raw_image, (IMG_SIZE, IMG_SIZE))[tf.newaxis]
conv_out = conv_model.predict_on_batch(image)
predictionsKxK = tf.reshape(conv_out, (K * K, conv_out.shape[-1]))
for layer in model.layers[1:]:
    predictionsKxK = layer(predictionsKxK)
'''}, why="the raw 0-255 image resized and fed to the base instead of resized_patch (not normalised)"),

    # ---- 2.xii saliency --------------------------------------------------------------------------
    dict(id="p2-xii-at-network-input", kind="variant", part="2.xii", regions={SALIENCY: '''
x = normalize_resize_image(raw_image, IMG_SIZE)[tf.newaxis]
tape.watch(x)
scores = logits_model(x)
top_class = int(np.argmax(scores[0]))
w = tape.gradient(scores[0, top_class], x)[0]
M = np.max(np.abs(w.numpy()), axis=2)
'''}, why="the gradient with respect to the 299 x 299 network input; numpy reductions"),
    dict(id="p2-xii-keras2-math", kind="variant", part="2.xii", regions={SALIENCY: '''
image = tf.expand_dims(normalize_resize_image(raw_image, IMG_SIZE), 0)
logits = logits_model(image)
top_class = tf.math.argmax(logits, axis=1).numpy()[0]
top_score = tf.gather(logits, top_class, axis=1)
gradients = tape.gradient(top_score, raw_image)
M = tf.math.reduce_max(tf.math.abs(gradients), axis=2)
'''}, why="tf.math spellings, tf.gather for the score, a numpy int top class"),
    dict(id="p2-xii-softmax-output", kind="mutant", part="2.xii", regions={SALIENCY: '''
probabilities = model(normalize_resize_image(raw_image, IMG_SIZE)[tf.newaxis])[0]
top_class = int(tf.argmax(probabilities))
w_ijc = tape.gradient(probabilities[top_class], raw_image)
M = tf.reduce_max(tf.abs(w_ijc), axis=-1)
'''}, why="gradient of the softmax probability instead of the pre-softmax class score"),
    dict(id="p2-xii-mean-channels", kind="mutant", part="2.xii", regions={SALIENCY: '''
class_scores = logits_model(normalize_resize_image(raw_image, IMG_SIZE)[tf.newaxis])[0]
top_class = int(tf.argmax(class_scores))
w_ijc = tape.gradient(class_scores[top_class], raw_image)
M = tf.reduce_mean(tf.abs(w_ijc), axis=-1)
'''}, why="mean over the colour channels instead of the max"),
    dict(id="p2-xii-no-abs", kind="mutant", part="2.xii", regions={SALIENCY: '''
class_scores = logits_model(normalize_resize_image(raw_image, IMG_SIZE)[tf.newaxis])[0]
top_class = int(tf.argmax(class_scores))
w_ijc = tape.gradient(class_scores[top_class], raw_image)
M = tf.reduce_max(w_ijc, axis=-1)
'''}, why="max of the signed gradient, without the absolute value"),
    dict(id="p2-xii-all-scores", kind="mutant", part="2.xii", regions={SALIENCY: '''
class_scores = logits_model(normalize_resize_image(raw_image, IMG_SIZE)[tf.newaxis])[0]
top_class = int(tf.argmax(class_scores))
w_ijc = tape.gradient(class_scores, raw_image)
M = tf.reduce_max(tf.abs(w_ijc), axis=-1)
'''}, why="gradient of all class scores (their sum) instead of the top class's score"),
    dict(id="p2-xii-unwatched-input", kind="mutant", part="2.xii", regions={SALIENCY: '''
image = normalize_resize_image(decode_jpeg(image_path), IMG_SIZE)[tf.newaxis]
class_scores = logits_model(image)[0]
top_class = int(tf.argmax(class_scores))
w_ijc = tape.gradient(class_scores[top_class], image)
M = tf.reduce_max(tf.abs(w_ijc), axis=-1)[0]
'''}, why="gradient with respect to a tensor the tape does not watch (the image read again)"),
]


# Students delete the hint comments (the part label with them) when they write their code: the
# same cases with every region's comments deleted must get the same verdicts.
CASES += [
    dict(id="p2-reference-no-comments", kind="variant", ci=True, part="2.ii", regions={}, comments="none",
         why="the reference with every region's comments deleted"),
    without_comments(CASES, "p2-ii-binary-crossentropy"),
    without_comments(CASES, "p2-vii-transposed"),
    without_comments(CASES, "p2-xii-no-abs"),
]
