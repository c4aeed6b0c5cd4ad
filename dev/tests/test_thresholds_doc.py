"""docs/thresholds.md prints the bars of tests/problem_N/bars_pN.py: every figure in a table's
"bar" column must be the module's constant (each row mapped to its constants here), and every
constant of the modules is either printed there or named below as one the docs leave out."""
import math
import re

import pytest

from grader import layout
from problem_1 import bars_p1
from problem_2 import bars_p2
from problem_3 import bars_p3

DOC = layout.REPO_ROOT / "docs" / "thresholds.md"
MODULES = {1: bars_p1, 2: bars_p2, 3: bars_p3}
PERCENT = 100.0  # a fraction the docs print in percent

# (problem, what the row's cells before the bar column start with) -> the constants its bar cell
# prints, in order, each with the factor from the module's unit to the docs' (1: the same unit).
ROWS = {
    (1, "linear, 5000 pts"): [("LINEAR_BAR", 1)],
    (1, "non_linear, 5000 pts"): [("NON_LINEAR_BAR", 1)],
    (1, "metrics, non_linear"): [("METRICS_TRAIN_FLOOR", 1), ("PRINTED_VAL_TOL", 1),
                                 ("LINEAR_RULE_FIT", PERCENT)],
    (1, "metrics kept apart"): [("APART_TRAIN_BAR", 1), ("APART_VAL_CEILING", 1), ("LEARNED_BAR", 1)],
    (1, "linear moved off the origin"): [("LINEAR_BAR", 1)],
    (1, "self-check linear"): [("LINEAR_BAR", 1)],
    (1, "circle / inner_circle"): [("BASIS_BAR", 1), ("MAX_FEATURES", 1)],
    (1, "`--type hog`"): [("HOG_MARGIN", 1), ("E2E_AGREEMENT", 1)],
    (2, "2.ii | the model outputs"): [("LOSS_REL_TOL", 1), ("METRIC_TOL", 1)],
    (2, f"2.ii | training accuracy after {bars_p2.TRAIN_STEPS} steps"): [("TRAIN_ACCURACY_BAR", PERCENT)],
    (2, "2.vii | planted patterns"): [("BRUTE_TIE", 1), ("BRUTE_FAR_GAP", 1)],
    (2, "2.vii | a flat image"): [("BRUTE_FLAT_TOL", 1)],
    (2, "2.x |"): [("CONV_TOL", 1)],
    (2, "2.xii |"): [("SALIENCY_TOL", PERCENT)],
    (3, "loss drop"): [("LOSS_DROP_BAR", 1)],
    (3, "max abs(V - r / (1 - GAMMA))"): [("VALUE_TOLERANCE", 1)],
    (3, "short runs"): [("SHORT_RUN_MARGIN", 1), ("SHORT_RUN_STANDARD_ERRORS", 1)],
}
# Constants the docs do not print in a bar column: rounding tolerances of closed-form checks
# (the docs name those checks without figures), and the training steps of 2.ii (in its row's
# check column, which the row's key above reads).
NOT_IN_DOCS = {
    1: {"CALL_TOL", "HINGE_REL_TOL", "HINGE_ABS_TOL", "SELFCHECK_HINGE_REL_TOL", "REGULARISER_TOL",
        "SELFCHECK_REGULARISER_TOL", "HOG_FEATURE_TOL", "SELFCHECK_HOG_FEATURE_TOL",
        "HOG_SCALE_FREE_MEAN_TOL"},
    2: {"BOTTLENECK_ATOL", "BOTTLENECK_RTOL", "PROBABILITIES_ATOL", "LOGITS_ATOL",
        "FULL_MODEL_ATOL", "PRINTED_ACCURACY_TOL", "INCEPTION_CONV_TOL", "TRAIN_STEPS"},
    3: {"TD_ERROR_TOL", "SEMI_GRADIENT_REL", "SEMI_GRADIENT_COSINE"},
}
NUMBER = re.compile(r"(?<![\w.])\d+(?:\.\d+)?(?:e-?\d+)?(?![\w.])")


def cells(line):
    return [c.strip() for c in line.strip().strip("|").split("|")]


def bar_rows(text):
    """(problem, the row's cells before its bar column joined by ' | ', its bar cell) of every
    table with a "bar" column, in each '## Problem N' section."""
    rows = []
    for section in re.split(r"^## ", text, flags=re.M)[1:]:
        m = re.match(r"Problem (\d)\b", section)
        if not m:
            continue
        lines = section.splitlines()
        for k, line in enumerate(lines):
            if not (line.startswith("|") and k + 1 < len(lines) and re.match(r"\|\s*-", lines[k + 1])):
                continue
            header = cells(line)
            if "bar" not in header:
                continue
            at = header.index("bar")
            for row in lines[k + 2:]:
                if not row.startswith("|"):
                    break
                c = cells(row)
                rows.append((int(m.group(1)), " | ".join(c[:at]), c[at]))
    return rows


def constants(module):
    return {name for name in vars(module) if name.isupper()}


def test_every_bar_in_the_docs_is_the_modules():
    rows = bar_rows(DOC.read_text(encoding="utf-8"))
    assert len(rows) >= len(ROWS)
    seen = set()
    for problem, lead, bar in rows:
        keys = [key for key in ROWS if key[0] == problem and lead.startswith(key[1])]
        assert len(keys) == 1, f"docs/thresholds.md, Problem {problem}: row {lead!r} matches {keys} of ROWS"
        key, = keys
        assert key not in seen, f"two rows match {key}"
        seen.add(key)
        printed = [float(x) for x in NUMBER.findall(bar)]
        module = MODULES[problem]
        expected = [getattr(module, name) * factor for name, factor in ROWS[key]]
        assert len(printed) == len(expected) and all(
            math.isclose(p, e, rel_tol=1e-9) for p, e in zip(printed, expected)), (
            f"docs/thresholds.md, Problem {problem}, row {lead!r}: the bar column {bar!r} prints "
            f"{printed}; bars_p{problem}.py has " + ", ".join(
                f"{name} = {getattr(module, name)!r}" for name, _ in ROWS[key]))
    assert seen == set(ROWS), f"rows of ROWS missing from docs/thresholds.md: {sorted(set(ROWS) - seen)}"


@pytest.mark.parametrize("problem", sorted(MODULES))
def test_every_bar_is_in_the_docs_or_named_as_left_out(problem):
    printed = {name for (p, _), names in ROWS.items() if p == problem for name, _ in names}
    defined = constants(MODULES[problem])
    assert printed <= defined, f"ROWS names constants bars_p{problem}.py lacks: {sorted(printed - defined)}"
    assert NOT_IN_DOCS[problem] <= defined, \
        f"NOT_IN_DOCS names constants bars_p{problem}.py lacks: {sorted(NOT_IN_DOCS[problem] - defined)}"
    assert not printed & NOT_IN_DOCS[problem], sorted(printed & NOT_IN_DOCS[problem])
    unplaced = defined - printed - NOT_IN_DOCS[problem]
    assert not unplaced, (f"bars_p{problem}.py defines {sorted(unplaced)}: print it in a bar column "
                          "of docs/thresholds.md (and map the row in ROWS) or add it to NOT_IN_DOCS")


def test_the_bars_modules_hold_numbers_only():
    """They ship with the self-checks: constants, nothing else (no grader-only logic)."""
    for problem, module in MODULES.items():
        names = {n for n in vars(module) if not n.startswith("__")}
        assert names == constants(module), f"bars_p{problem}.py defines {sorted(names - constants(module))}"
        for name in names:
            value = getattr(module, name)
            assert isinstance(value, (int, float)) and not isinstance(value, bool), (name, value)
