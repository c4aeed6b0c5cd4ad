"""Problem 3's pass marks: the one place each is set (shipped with the self-checks).

The graded checks of the Critic (test_a2c.py, test_a2c_grading.py) and the sweep
(dev/bench/sweep_a2c_critic.py) read them from here; what the sweep measured against each bar is
in docs/thresholds.md (dev/tests/test_thresholds_doc.py checks the two agree).
"""

# ---- 3.v: the Critic ------------------------------------------------------------------------
LOSS_DROP_BAR = .5           # max ratio of the last-10 mean squared TD error to the first (400 steps)
VALUE_TOLERANCE = .15        # max |V(s) - 1 / (1 - GAMMA)| after 1000 steps with a constant reward
TD_ERROR_TOL = 1e-4          # max abs difference of the TD errors to r + GAMMA * V(s') - V(s)
SEMI_GRADIENT_REL = 1e-2     # max relative distance of the linear critic's step to the semi-gradient's
SEMI_GRADIENT_COSINE = .999  # min cosine of the critic's step with the semi-gradient step

# ---- 3.vi: short training runs --------------------------------------------------------------
SHORT_RUN_MARGIN = 30.       # min lead of the trained policy's mean test reward over a random one's
SHORT_RUN_STANDARD_ERRORS = 4  # ... or this many standard errors of the difference, where that is more
