"""What the student's self-check and the course's grading both need, in one copy: the graded and
given files, the handout's part labels and their order, where the data sets go, and how an error
reads to a student (a one-line Keras 3 hint for a known Keras 2 habit, the message without
terminal colours or Keras's "Exception encountered when calling" wrapper).

Shipped with the starter kit (tests/kit.py imports it); the course's grading uses this same
file. The standard library only.
"""
from __future__ import annotations

import ast
import importlib.util
import os
import re
import sys
import traceback
from pathlib import Path

# Files students fill in; everything else in a Problem folder is given code.
GRADED = {1: ("svm_tf",), 2: ("retrain", "classify", "detect"), 3: ("A2C",)}
GIVEN = {1: ("utils", "HOG"), 2: ("utils", "arguments"), 3: ("cartpole-test", "a2c_utils")}
# Where a student puts each data set in the kit (the handout's places), by data-set folder.
DATA_PLACES = {"P1_pedestrians": "Problem_1", "P2_cats_and_dogs": "Problem_2/datasets"}

# A part label as the handout writes it: "1.ii"; with PROBLEM_OR_PART_RE a whole problem ("1") too.
PART_RE = re.compile(r"([123])\.([ivxlc]+)")
PROBLEM_OR_PART_RE = re.compile(r"[123](\.[ivxlc]+)?")
# The label a graded region and a stub carry: "Problem 1 (ii)".
REGION_LABEL_RE = re.compile(r"Problem (\d+) \(([ivxlc]+)\)")
_ROMAN = {"i": 1, "v": 5, "x": 10, "l": 50, "c": 100}


def roman_value(numeral: str) -> int:
    total = 0
    for ch, nxt in zip(numeral, numeral[1:] + " "):
        value = _ROMAN.get(ch, 0)
        total += -value if _ROMAN.get(nxt, 0) > value else value
    return total


def part_key(label: str) -> tuple[int, int]:
    """Sort key of a part label ('2.xii' after '2.x'), the handout's order."""
    problem, _, roman = label.partition(".")
    return (int(problem) if problem.isdigit() else 0, roman_value(roman))


def part_label(part: str) -> str:
    """'1.ii' -> 'Problem 1 (ii)', the label the regions carry."""
    problem, _, roman = part.partition(".")
    return f"Problem {problem} ({roman})"


def part_of_label(label: str) -> str:
    """'Problem 1 (ii)' -> '1.ii'."""
    m = REGION_LABEL_RE.fullmatch(label)
    if not m:
        raise ValueError(f"not a part label: {label!r}")
    return f"{m.group(1)}.{m.group(2)}"


def datasets_dir(repo_root) -> Path:
    """Where the real data sets live: $KIT_DATASETS, else ../shared/datasets beside the repository."""
    env = os.environ.get("KIT_DATASETS")
    return Path(env) if env else Path(repo_root).parent / "shared" / "datasets"



# Errors Keras 3 raises for habits students bring from Keras 2 (texts as Keras 3.16 words them),
# each with the Keras 3 way in one line. A third entry, where given, must appear in a traceback
# frame's file name (the message alone is too common).
KERAS3_HINTS = [
    (r"Argument\(s\) not recognized: \{'lr'",
     "Keras 3 way: optimizers take learning_rate=..., not lr=... (e.g. SGD(learning_rate=0.01)).", None),
    (r"object has no attribute 'output_shape'",
     "Keras 3 way: a layer has no .output_shape; use layer.output.shape (a tuple), or model.output_shape.",
     None),
    (r"'KerasTensor' object has no attribute 'get_shape'|'tuple' object has no attribute 'as_list'",
     "Keras 3 way: a tensor's .shape is a plain tuple: use x.shape (or list(x.shape)), not "
     "x.get_shape().as_list().", None),
    (r"Cannot convert '\d+' to a shape",
     "Keras 3 way: shapes are tuples: Input(shape=(2048,)), not Input(shape=2048).", None),
    (r"object is not iterable",
     "Keras 3 way: Sequential takes a list of layers: Sequential([layer]), not Sequential(layer).",
     "sequential.py"),
    (r"Layer InputLayer has no positional arguments|You cannot add a different Input layer",
     "Keras 3 way: an Input (InputLayer) may only come first in a Sequential; to stack layers on a "
     "model, put the model itself in the list or call it on a tensor (functional API).", None),
    # Not a Keras 2 habit: the error points at the optimizer, while the cause is in the loss.
    (r"No gradients provided for any variable",
     "No gradient reached any weight from your loss: it must depend on the weights through "
     "TensorFlow operations under the GradientTape (a tf.stop_gradient over all of it, or a "
     "numpy conversion, cuts that path).", None),
]


def hint_for(texts_and_files) -> str | None:
    """The Keras 3 hint for [(message, [frame file names]), ...] (an error and its causes)."""
    for text, files in texts_and_files:
        for pattern, hint, in_file in KERAS3_HINTS:
            if re.search(pattern, text) and (in_file is None or any(in_file in f for f in files)):
                return hint
    return None


def error_chain(exc: BaseException):
    """[(message, frame file names)] of an error and its causes / contexts."""
    out, seen = [], set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        out.append((str(exc), [f.filename for f in traceback.extract_tb(exc.__traceback__)]))
        exc = exc.__cause__ or exc.__context__
    return out


_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_KERAS_WRAP = re.compile(r"^Exception encountered when calling (?P<where>[\w.]+)\(\)\.\s*\n\s*\n(?P<inner>.*?)"
                         r"(\n\s*\nArguments received by .*)?$", re.S)


MAX_LINE = 300  # characters: a longer line of a message (a dump of values) is summarised


def short_lines(text: str, width: int = MAX_LINE) -> str:
    """text with every line of more than `width` characters cut, saying how long it was."""
    keep = width - 40
    return "\n".join(line if len(line) <= width else
                     f"{line[:keep]} ... ({len(line) - keep} more characters)"
                     for line in text.split("\n"))


def clean_message(text: str) -> str:
    """An error's message as a student should read it: no terminal colour codes, and Keras 3's
    "Exception encountered when calling SVM.call()" wrapper reduced to the error inside it."""
    text = _ANSI.sub("", text)
    m = _KERAS_WRAP.match(text.strip())
    if m and m.group("inner").strip():
        inner = m.group("inner").strip()
        if re.fullmatch(r"Problem \d \([ivxlc]+\): [^\n]*", inner):  # a stub's own line
            return inner
        return f"{inner} (in {m.group('where')}())"
    return text


# ---- a problem's files as modules ------------------------------------------------------------

def imports(text: str, candidates) -> list[str]:
    """The names among `candidates` that the code imports at top level or anywhere inside
    (`import utils`, `from HOG import ...`), in order of first appearance."""
    try:
        tree = ast.parse(text)
    except SyntaxError:
        return []  # the import itself reports the syntax error
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name.split(".")[0] for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module.split(".")[0]]
        else:
            continue
        found += [n for n in names if n in candidates and n not in found]
    return found


def exec_file(modname: str, path, siblings: dict, file_as=None):
    """The module `modname` made from the file at `path`, with `siblings` in sys.modules while
    it runs (restored afterwards). Raises whatever the file's code raises; the bytes are
    compiled as the interpreter would (PEP 263: a BOM or an encoding cookie is honoured)."""
    module = importlib.util.module_from_spec(importlib.util.spec_from_file_location(modname, path))
    if file_as is not None:
        module.__file__ = str(file_as)  # paths relative to the file land where the student's file is
    saved = {s: sys.modules.get(s) for s in siblings}
    sys.modules.update(siblings)
    sys.modules[modname] = module
    try:
        exec(compile(Path(path).read_bytes(), str(path), "exec"), module.__dict__)
    except BaseException:
        sys.modules.pop(modname, None)
        raise
    finally:
        for s, old in saved.items():
            if old is None:
                sys.modules.pop(s, None)
            else:
                sys.modules[s] = old
    return module


class LazyModule:
    """Stands for a Problem file's module and imports it on first use (`_module`, given by the
    self-check and the grader each): a file that does not import fails the checks that use it,
    not the collection of all of them. Attribute reads and writes (monkeypatch) go to the module."""

    __slots__ = ()

    def _module(self):
        raise NotImplementedError

    def __getattr__(self, attr):
        # pytest's collection probes every module-level object for markers and dunders:
        # those probes must not import the file.
        if attr.startswith("_") or attr == "pytestmark":
            raise AttributeError(attr)
        return getattr(self._module(), attr)

    def __setattr__(self, attr, value):
        setattr(self._module(), attr, value)

    def __delattr__(self, attr):
        delattr(self._module(), attr)

    def __dir__(self):
        return dir(self._module())
