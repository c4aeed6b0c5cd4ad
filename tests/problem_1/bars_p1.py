"""Problem 1's pass marks: the one place each is set (shipped with the self-checks).

The grading tests (test_svm_grading.py), the self-checks (test_svm.py) and the sweep
(dev/sweep/sweep_p1.py) read them from here; what the sweeps measured against each bar, and its
margin, is in docs/thresholds.md (dev/tests/test_thresholds_doc.py checks the two agree).
Accuracies are in percent of the points predicted. Closed-form checks whose tolerance only one
test uses keep it beside the check.
"""

# ---- 1.ii: svm() trained on the toy data sets -----------------------------------------------
LINEAR_BAR = 97.0            # min accuracy on the linear data set (10 epochs; grading and self-check)
NON_LINEAR_BAR = 72.0        # min accuracy on the non-linear data set (5000 points, 20 epochs)
METRICS_TRAIN_FLOOR = 50.0   # printed training accuracy of epoch 5 must exceed this (metrics test)
PRINTED_VAL_TOL = 0.11       # max gap, in points, of the printed val accuracy to the model's own labels'
LINEAR_RULE_FIT = 0.99       # min share of svm()'s predicted labels a hard-margin LinearSVC fits
LEARNED_BAR = 90.0           # min accuracy on new points after training with flipped eval labels
APART_TRAIN_BAR = 95.0       # min printed training accuracy, eval labels flipped (metrics kept apart)
APART_VAL_CEILING = 5.0      # max printed val accuracy, eval labels flipped (metrics kept apart)

# ---- 1.ii: closed forms shared by the grading tests and the self-checks ---------------------
CALL_TOL = 1e-4              # max abs difference of SVM.call's decision values to xW - b
HINGE_REL_TOL = 1e-5         # relative tolerance of loss (lam = 0) to the mean hinge loss (64 points)
HINGE_ABS_TOL = 1e-6         # absolute tolerance of the same comparison
SELFCHECK_HINGE_REL_TOL = 1e-4  # the self-check's: its 3 hand-picked points, one float32 mean
REGULARISER_TOL = 1e-4       # max distance of the regulariser's coefficient to 1 (or to 0.5)
SELFCHECK_REGULARISER_TOL = 1e-4  # the self-check's: max abs difference of its loss to lam * ||W||^2

# ---- 1.vi: basis functions ------------------------------------------------------------------
BASIS_BAR = 95.0             # min accuracy of LinearSVC and of svm() on the basis features
MAX_FEATURES = 64            # max feature columns a basis function may return (checked before a fit)

# ---- 1.viii: get_hog_data -------------------------------------------------------------------
HOG_FEATURE_TOL = 1e-5       # max abs difference of the descriptors to the numpy HOG's
SELFCHECK_HOG_FEATURE_TOL = 1e-4  # the self-check's, looser: it only tells a split's own images from others
# HOG is scale-free but for rounding: images scaled to [0, 1] first break the channel ties of
# the dominant gradient differently. Accepted when each image's mean abs difference is below this
# (photographs / 255: at most 9.1e-4; the HOG of another image: 0.15; of the grey image: 0.087).
HOG_SCALE_FREE_MEAN_TOL = 3e-3

# ---- 1.ix: `python svm_tf.py --type hog`, end to end ----------------------------------------
HOG_MARGIN = 8.0             # the saved model's test accuracy may trail LinearSVC's by this many points
E2E_AGREEMENT = 1.0          # max percent of test images where the printed / saved results and the model differ
