"""Problem 2 (vi): evaluate the retrained model on the test images.

    python classify.py --test_image_dir datasets/test/

Prints the filename of every misclassified image, the number of images and the accuracy.
Needs trained_models/trained.keras: run retrain.py first.
"""
import argparse
import sys

import numpy as np
import tensorflow as tf  # noqa: F401 (solutions use tf.*)

from utils import IMG_SIZE, LABELS, InputError, image_generator, load_trained_model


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
    parser.add_argument("--test_image_dir", type=str, default="datasets/test/",
                        help="folder with one sub-folder per class (%(default)s)")
    flags = parser.parse_args(argv)
    try:
        model = load_trained_model()
        classify(model, flags.test_image_dir)
    except InputError as exc:
        sys.exit(f"error: {exc}")


if __name__ == "__main__":
    main()
