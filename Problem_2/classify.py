"""Problem 2 (vi): evaluate the retrained model (trained_models/trained.keras) on the test images.

    python classify.py --test_image_dir datasets/test/
"""
import os

from arguments import classify_args

if __name__ == "__main__":
    classify_args()  # --help and a wrong option answer before TensorFlow loads (seconds)

import utils  # noqa: E402,F401  (first: it loads TensorFlow without its start-up notices)
import numpy as np  # noqa: E402
import tensorflow as tf  # noqa: E402,F401 (solutions use tf.*)
from utils import (IMG_SHAPE, IMG_SIZE, LABELS, check_image_folder, decode_jpeg,  # noqa: E402,F401
                   image_generator, in_folder, load_trained_model, maybe_makedirs, normalize_image,
                   normalize_resize_image, resize_image, script_errors, untrained_note)

PROBLEM_DIR = os.path.dirname(os.path.abspath(__file__))


def classify(model, test_dir):
    """Classifies all images in test_dir with model: prints the filename of every misclassified
    image, the number of images and the accuracy."""
    test_img_gen = image_generator.flow_from_directory(
        test_dir,
        target_size=(IMG_SIZE, IMG_SIZE),
        classes=LABELS,
        batch_size=1,
        shuffle=False,
        interpolation="bilinear",
    )

    ######### Your code starts here #########
    # Problem 2 (vi): classify all images in the given folder and print the filename of
    # every misclassified image.
    # Calculate the accuracy (a fraction in [0, 1]) and the number of test samples (num_test).
    # test_img_gen yields one (image batch, one-hot label batch) per next(test_img_gen);
    # its list attribute filenames holds the image filenames in the same order, and
    # test_img_gen.samples is the number of images.
    num_test = test_img_gen.samples
    correct = 0
    for filename in test_img_gen.filenames:
        image, label = next(test_img_gen)
        predicted = int(np.argmax(model.predict_on_batch(image)[0]))
        is_correct = predicted == int(np.argmax(label[0]))
        correct += int(is_correct)
        if not is_correct:
            print(f"{filename} (predicted {LABELS[predicted]})")
    accuracy = correct / num_test
    ######### Your code ends here #########

    print(f"Evaluated on {num_test} samples.")
    print(f"Accuracy: {accuracy * 100:.0f}%")


def main(argv=None):
    flags = classify_args(argv)  # a folder given is relative to the current one, the default not
    test_dir = flags.test_image_dir or os.path.relpath(os.path.join(PROBLEM_DIR, "datasets", "test"))
    with script_errors("classify.py"):
        check_image_folder(test_dir, "--test_image_dir", "test")  # before the model loads
        with in_folder(PROBLEM_DIR):  # trained_models/ is in this script's folder
            model, note = load_trained_model(), untrained_note()
        classify(model, test_dir)
        if note:
            print(f"NOTE: {note}")


if __name__ == "__main__":
    main()
