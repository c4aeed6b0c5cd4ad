"""The written half of the hand-in: every part of the handout answered in the PDF, in order.

A part is written when the handout asks for an answer in words or numbers, or for a plot in
the write-up; the parts that only ask for code are in submission.zip. Each part lists the
figures it needs: the file writeup/writeup.tex includes from writeup/figures/, where the
kit's script writes it (None: you save it by hand) and the command that makes it, run from
its folder. tools/make_writeup.py reads this table, and writeup/writeup.tex follows it.

The questions are short versions of the handout's, in a small markup that both LaTeX and
matplotlib can show: `code` and $math$ (LaTeX math that matplotlib's mathtext also draws).
"""
import re
from dataclasses import dataclass


@dataclass(frozen=True)
class Figure:
    name: str                       # its file in writeup/figures/
    folder: str                     # where its command runs, from the kit's folder
    command: str                    # the command that makes it (or shows it, for a screenshot)
    plot: str | None = None         # where the script writes it, from the kit's folder; None: by hand
    drawn_by: tuple[str, ...] = ()  # graded files whose code drew it: older than them, it is stale
    how: str = ""                   # what to choose, or what to capture by hand
    optional: bool = False          # the handout does not ask for it; it backs an answer up

    @property
    def run(self) -> str:
        return f"cd {self.folder} && {self.command}"


@dataclass(frozen=True)
class Part:
    problem: int
    part: str                       # the numeral as the handout prints it
    question: str
    figures: tuple[Figure, ...] = ()

    @property
    def label(self) -> str:
        return f"Problem {self.problem} ({self.part})"


SVM = ("Problem_1/svm_tf.py",)
# A detection plot comes from detect.py's code and the classifier retrain.py trained.
DETECT = ("Problem_2/detect.py", "Problem_2/retrain.py")


def svm_plot(name, options):
    return Figure(name, "Problem_1", f"python svm_tf.py {options}", plot=f"plots/{name}", drawn_by=SVM)


def detect_plot(name, scheme, image, how, plot=None):
    """detect.py keeps each detection scheme's own copy of detect.png (detect_brute.png, ...)."""
    return Figure(name, "Problem_2", f"python detect.py --scheme {scheme} --image {image}",
                  plot=plot or f"plots/detect_{scheme}.png", drawn_by=DETECT, how=how)


def tensorboard_screenshot(name, how):
    return Figure(name, "Problem_2", "tensorboard --logdir=retrain_logs",
                  drawn_by=("Problem_2/retrain.py",),
                  how=f"open http://127.0.0.1:6006, GRAPHS tab, run graph: {how}", optional=True)


PARTS = [
    Part(1, "i", "Using the notation of Figure 1, prove that the perpendicular distance between the "
                 "two planes is $2/\\Vert w\\Vert$, so that minimizing $\\Vert w\\Vert$ maximizes "
                 "the margin."),
    Part(1, "iii", "Linearly separable data (`--type linear`): how does your SVM do? Include the plot.",
         (svm_plot("svm_linear.png", "--type linear"),)),
    Part(1, "iv", "Nonlinear data (`--type non_linear`): how does your SVM do? Explain why it makes "
                  "the misclassifications the way it does. Include the plot.",
         (svm_plot("svm_non_linear.png", "--type non_linear"),)),
    Part(1, "v", "Circle data with identity features (`--type circle`, `--type inner_circle`): how did "
                 "your classifier perform, and why? Intuitively, which basis functions would give the "
                 "best SVM classifier? Include both plots.",
         (svm_plot("svm_basis_circle_identity.png", "--type circle"),
          svm_plot("svm_basis_inner_circle_identity.png", "--type inner_circle"))),
    Part(1, "vi", "With your basis functions `circle_phi` and `inner_circle_phi` (`--feature custom`): "
                  "include the plots of both data sets.",
         (svm_plot("svm_basis_circle_custom.png", "--type circle --feature custom"),
          svm_plot("svm_basis_inner_circle_custom.png", "--type inner_circle --feature custom"))),
    Part(1, "vii", "Your basis functions for the circle data are nonlinear: explain why the SVM is "
                   "still a linear classifier."),
    Part(1, "ix", "HOG + SVM pedestrian classifier (`--type hog`): what is its test accuracy? Submit a "
                  "visualization of HOG features overlapped on a pedestrian image of your choice.",
         (Figure("p1_ix_hog_pedestrian.png", "Problem_1", "jupyter notebook hog_visualization.ipynb",
                 drawn_by=SVM,
                 how="after python svm_tf.py --type hog, draw view_weighted_hog(k, show_image=True) "
                     "for a pedestrian k, right-click the figure, Save Image As"),)),
    Part(2, "iv", "In TensorBoard's GRAPHS tab: what is the dimension of each bottleneck image "
                  "summary? How many parameters (weights + biases) does this retraining optimize?",
         (tensorboard_screenshot("p2_iv_tensorboard_classifier.png",
                                 "a screenshot of the classifier at the bottom of the graph"),)),
    Part(2, "v", "Training the full model on the images instead of the classifier on precomputed "
                 "bottlenecks: besides the time, what might keep the classifier from converging? "
                 "(Hint: dropout layers.)"),
    Part(2, "viii", "Brute-force sliding windows: include the detection plot for your favorite image "
                    "in `datasets/catswithdogs/`.",
         (detect_plot("p2_viii_detect_brute.png", "brute", "datasets/catswithdogs/<image>.jpg",
                      "your favorite image"),)),
    Part(2, "ix", "In TensorBoard's GRAPHS tab, find the output of the final convolutional layer "
                  "(`mixed10`): what operation does it feed into? How is the feature vector of the "
                  "whole image computed from the feature vectors of the image regions?",
         (tensorboard_screenshot("p2_ix_tensorboard_mixed10.png",
                                 "search mixed10, a screenshot of it and the node it feeds"),)),
    Part(2, "xi", "Convolutional $K \\times K$ detection: include the detection plot for your favorite "
                  "image in `datasets/catswithdogs/`.",
         (detect_plot("p2_xi_detect_conv.png", "conv", "datasets/catswithdogs/<image>.jpg",
                      "your favorite image"),)),
    Part(2, "xiii", "Saliency maps: include the results on a correctly and on an incorrectly classified "
                    "image from `datasets/test/`. What is the network looking at when it gets it wrong?",
         (detect_plot("p2_xiii_saliency_correct.png", "saliency", "datasets/test/<class>/<image>.jpg",
                      "an image that classify.py gets right", plot="plots/saliency.png"),
          detect_plot("p2_xiii_saliency_incorrect.png", "saliency", "datasets/test/<class>/<image>.jpg",
                      "an image that classify.py lists as misclassified", plot="plots/saliency.png"))),
    Part(3, "i", "Show that $\\nabla_\\theta J(\\theta) = \\mathbf{E}_{\\tau \\sim \\pi_\\theta(\\tau)}"
                 "[\\nabla \\log \\pi_\\theta(\\tau)\\, r(\\tau)]$. Hint: $f(t) \\nabla_x \\log f(t) = "
                 "\\nabla_x f(t)$."),
    Part(3, "ii", "Justify why Equation (9) works: comment on the direction and magnitude of the "
                  "updates in Equation (8). A justification, not a formal proof."),
    Part(3, "iii", "Given the intuition of part (ii), explain why policy gradient is susceptible to "
                   "high variance."),
    Part(3, "iv", "Why must the discount factor of Equation (10) be smaller than 1 ($\\gamma < 1$)? "
                  "For a time $t$ of episode $i$, think about how $\\gamma$ scales the rewards for "
                  "$t' > t$."),
    # The handout numbers two parts (iv): this is the second.
    Part(3, "iv", "How many layers does the Actor network in `A2C.py` have? Which activation "
                  "functions does it use?"),
    Part(3, "vi", "Train your actor-critic (`python A2C.py`) and include the plot of the reward "
                  "accumulated over each training episode.",
         (Figure("p3_reward_history.png", "Problem_3", "python A2C.py",
                 plot="plots/p3_reward_history.png", drawn_by=("Problem_3/A2C.py",)),)),
]


def figures():
    """(part, figure) for every figure, in the handout's order."""
    return [(part, fig) for part in PARTS for fig in part.figures]


def shared_plots() -> set[str]:
    """Plot files that several figures' commands overwrite: each run's plot is kept by hand
    (make_writeup.py --take), since the file alone cannot say which run drew it."""
    plots = [fig.plot for _, fig in figures() if fig.plot]
    return {p for p in plots if plots.count(p) > 1}


# ---- the questions' markup: `code` and $math$ -------------------------------------------
SEGMENT = re.compile(r"(`[^`]*`|\$[^$]*\$)")
LATEX_SPECIAL = {"\\": r"\textbackslash{}", "{": r"\{", "}": r"\}", "_": r"\_", "&": r"\&",
                 "%": r"\%", "#": r"\#", "^": r"\^{}", "~": r"\~{}", "<": r"\textless{}",
                 ">": r"\textgreater{}"}


def latex_escape(text: str) -> str:
    return "".join(LATEX_SPECIAL.get(c, c) for c in text)


def latex(text: str) -> str:
    """The question as LaTeX: `code` in \\texttt, $math$ as it is, the rest escaped."""
    out = []
    for seg in SEGMENT.split(text):
        if seg.startswith("`"):
            out.append(r"\texttt{" + latex_escape(seg[1:-1]) + "}")
        elif seg.startswith("$"):
            out.append(seg)
        else:
            out.append(latex_escape(seg))
    return "".join(out)


def plain(text: str) -> str:
    """The question for matplotlib: code as plain text, $math$ left for its mathtext."""
    return "".join(seg[1:-1] if seg.startswith("`") else seg for seg in SEGMENT.split(text))
