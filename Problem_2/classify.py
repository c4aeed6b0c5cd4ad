"""Problem 2 (vi): evaluate the retrained model on the test images.

    python classify.py --test_image_dir datasets/test/

Prints the filename of every misclassified image, the number of images and the accuracy.
Needs trained_models/trained.keras: run retrain.py first.
"""
import argparse
import os
import sys

import utils  # noqa: E402,F401  (first: it loads TensorFlow without its start-up notices)

import numpy as np  # noqa: E402
import tensorflow as tf  # noqa: E402,F401 (solutions use tf.*)

from utils import (IMG_SIZE, LABELS, InputError, check_image_folder, image_generator,  # noqa: E402
                   in_folder, load_trained_model, untrained_note)

PROBLEM_DIR = os.path.dirname(os.path.abspath(__file__))


def classify(model, test_dir):
    """
    Classifies all images in test_dir
    :param model: Model to be evaluated
    :param test_dir: Directory including the images
    :return: None
    """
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
    parser = argparse.ArgumentParser(description="Classify the test images with the "
                                                 "retrained model.")
    parser.add_argument("--test_image_dir", type=str, default=None,
                        help="folder with one sub-folder per class (default: datasets/test/ "
                             "in the Problem_2 folder)")
    flags = parser.parse_args(argv)
    # datasets/test/ and trained_models/ are relative to this script's folder; a folder given
    # on the command line is relative to the current one.
    test_dir = flags.test_image_dir or os.path.relpath(os.path.join(PROBLEM_DIR, "datasets", "test"))
    try:
        check_image_folder(test_dir, "--test_image_dir", "test")  # before the model loads
        with in_folder(PROBLEM_DIR):
            model = load_trained_model()
            note = untrained_note()
        classify(model, test_dir)
        if note:
            print(f"NOTE: {note}")
    except InputError as exc:
        sys.exit(f"error: {exc}")


if __name__ == "__main__":
    main()
