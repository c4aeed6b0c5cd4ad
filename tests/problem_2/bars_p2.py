"""Problem 2's pass marks: the one place each is set (shipped with the self-checks).

The grading tests (test_p2_grading.py, test_p2_inception_grading.py), the self-checks
(test_p2_selfcheck.py) and the sweep (dev/sweep/sweep_p2.py) read them from here; what the sweep
measured against each bar is in docs/thresholds.md (dev/tests/test_thresholds_doc.py checks the
two agree). Closed-form checks whose tolerance only one test uses keep it beside the check.
"""

# ---- 2.i: get_bottleneck_dataset ------------------------------------------------------------
BOTTLENECK_ATOL = 1e-3       # max abs difference of a bottleneck vector to the base's output
BOTTLENECK_RTOL = 1e-3       # the grading test's allowance on top, relative to the vector's largest entry

# ---- 2.ii / 2.iii: the classifier and the full model ----------------------------------------
PROBABILITIES_ATOL = 1e-5    # max abs difference of an output to softmax(scores) to count as probabilities
LOGITS_ATOL = 1e-4           # max abs difference of an output to the scores to count as logits
FULL_MODEL_ATOL = 1e-5       # max abs difference of the full model's output to its own classifier's
LOSS_REL_TOL = 1e-3          # max gap of the loss to the cross-entropy, relative to max(1, cross-entropy)
METRIC_TOL = 1e-6            # max gap of the metric to the 3-class accuracy (0.5 on the test's batch)
TRAIN_STEPS = 50             # SGD steps of the given training code before TRAIN_ACCURACY_BAR applies
TRAIN_ACCURACY_BAR = 0.80    # min training accuracy (fraction) on the separable bottleneck set

# ---- 2.iv / 2.vi: classify ------------------------------------------------------------------
PRINTED_ACCURACY_TOL = 0.51  # max gap, in points, of the printed accuracy to the share classified right

# ---- 2.vii: brute force ---------------------------------------------------------------------
BRUTE_TIE = 0.02             # max amount the top score may exceed the score of the window holding a pattern
BRUTE_FAR_GAP = 0.2          # min amount the holding window must outscore every window 2+ cells away
BRUTE_FLAT_TOL = 1e-3        # max abs difference of an inner window's probabilities on a flat image

# ---- 2.x: convolutional K x K ---------------------------------------------------------------
CONV_TOL = 2e-3              # max offset of the regions' mean scores to the pooled image's, times max(1, max logit)
INCEPTION_CONV_TOL = 1e-3    # the same offset on Inception-v3 (absolute)

# ---- 2.xii: saliency ------------------------------------------------------------------------
SALIENCY_TOL = 0.05          # max relative difference of M to finite differences, after the best scale
