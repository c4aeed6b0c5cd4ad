"""The command lines of retrain.py, classify.py and detect.py (given code: nothing to fill in here).

No TensorFlow here: the scripts parse their arguments with these functions before they import
TensorFlow (which takes seconds), so that --help and a mistyped option answer at once.
"""
import argparse

STEPS = 5000  # retrain.py: training steps (batches of BATCH_SIZE bottleneck vectors)
WEIGHTS_FILE = "inception_v3_weights_tf_dim_ordering_tf_kernels_notop.h5"  # Keras's, no top
SCHEMES = ["brute", "conv", "saliency"]


def retrain_args(argv=None):
    parser = argparse.ArgumentParser(description="Retrain Inception-v3's top layer on cats, "
                                                 "dogs and negatives.")
    parser.add_argument("--image_dir", type=str, default=None,
                        help="folder with one sub-folder per class (default: datasets/train "
                             "in the Problem_2 folder)")
    parser.add_argument("--weights", type=str, default="imagenet",
                        help="'imagenet' (default, downloaded once), the path of a local "
                             f"{WEIGHTS_FILE}, 'none' (untrained backbone, smoke runs only) or "
                             "'stand-in' (a small random CNN with Inception-v3's interface: "
                             "checks that the scripts work together, in seconds)")
    parser.add_argument("--steps", type=int, default=STEPS,
                        help="training steps of the classifier (%(default)s)")
    flags = parser.parse_args(argv)
    if flags.steps < 1:
        parser.error("--steps must be at least 1")
    return flags


def classify_args(argv=None):
    parser = argparse.ArgumentParser(description="Classify the test images with the "
                                                 "retrained model.")
    parser.add_argument("--test_image_dir", type=str, default=None,
                        help="folder with one sub-folder per class (default: datasets/test/ "
                             "in the Problem_2 folder)")
    return parser.parse_args(argv)


def detect_args(argv=None):
    parser = argparse.ArgumentParser(description="Detect cats and dogs in an image.")
    parser.add_argument("--image", type=str, required=True, help="path of the image")
    parser.add_argument("--scheme", type=str, required=True, choices=SCHEMES,
                        help="brute: sliding windows; conv: the last convolution's regions; "
                             "saliency: saliency map")
    return parser.parse_args(argv)
