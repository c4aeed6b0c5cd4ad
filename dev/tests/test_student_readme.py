"""The starter kit's README is the students' one (instructor test of grader/commands/make_starter.py).

It must say how to set up, where the data goes, each part's command and how to submit, and
state truthfully which parts the shipped self-checks cover: counted here independently,
from the part markers of the starter's own test files (parsed, not grepped).
"""
import ast
import re

import pytest


from grader.commands import make_starter


@pytest.fixture(scope="module")
def starter(tmp_path_factory):
    out = tmp_path_factory.mktemp("starter") / "kit"
    report = make_starter.write_starter(out)
    return out, report


def shipped_part_counts(root):
    counts = {}
    for test in (root / "tests").rglob("test_*.py"):
        for node in ast.walk(ast.parse(test.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef):
                for dec in node.decorator_list:
                    if isinstance(dec, ast.Call) and ast.unparse(dec.func).endswith("mark.part"):
                        label = dec.args[0].value if dec.args else dec.keywords[0].value.value
                        counts[label] = counts.get(label, 0) + 1
    return counts


def test_readme_is_for_students(starter):
    root, _ = starter
    text = (root / "README.md").read_text(encoding="utf-8")
    for instructor_only in ("make_starter", "make-starter", "dev/", ".ci/", "../shared"):
        assert instructor_only not in text, f"the student README mentions {instructor_only!r}"
    for needed in ("pip install -r requirements.txt", "Problem_1/pedestrian_dataset.npz",
                   "P4_cats_and_dogs.zip", "Problem_2/datasets", "python tools/make_submission.py",
                   "Apple-silicon", "{{"):
        if needed == "{{":
            assert needed not in text, "a template placeholder was left in the README"
        else:
            assert needed in text, f"the student README does not say {needed!r}"


def test_every_command_names_a_shipped_script_and_its_options(starter):
    root, _ = starter
    text = (root / "README.md").read_text(encoding="utf-8")
    folder = None
    commands = 0
    for line in text.splitlines():
        if m := re.match(r"cd (?:\.\./)?(Problem_\d)", line):
            folder = m.group(1)
        m = re.match(r"python ([\w-]+\.py)(.*?)(#|$)", line.strip())
        if m and folder:
            script = root / folder / m.group(1)
            assert script.is_file(), f"README runs {folder}/{m.group(1)}, which the kit lacks"
            # The script's own text and the given files it imports (Problem_2/arguments.py).
            own = script.read_text(encoding="utf-8")
            texts = [own] + [sib.read_text(encoding="utf-8") for sib in script.parent.glob("*.py")
                             if re.search(rf"^\s*(from|import) {re.escape(sib.stem)}\b", own, re.M)]
            for option in re.findall(r"(--[a-z_]+)", m.group(2)):
                assert any(f'"{option}"' in t for t in texts), \
                    f"README passes {option} to {m.group(1)}, which does not define it"
            commands += 1
    assert commands >= 10, f"only {commands} commands found in the README's run section"


def test_self_check_table_matches_the_shipped_tests(starter):
    root, report = starter
    text = (root / "README.md").read_text(encoding="utf-8")
    counts = shipped_part_counts(root)
    parts = {f"{p}.{r}" for msgs in report.values() for m in msgs
             for p, r in [re.match(r"Problem (\d+) \(([ivxlc]+)\)", m).groups()]}
    assert len(parts) >= 11
    table = text.split("What the shipped self-checks cover:")[1]
    for part in parts:
        row = re.search(rf"^\| {re.escape(part)} \| (.*?) \|$", table, re.M)
        assert row, f"part {part} is missing from the self-check table"
        if part in counts:
            assert row.group(1).startswith(f"{counts[part]} test"), \
                f"{part}: the README says {row.group(1)!r}, the starter ships {counts[part]} tests"
        else:
            assert "not checked here" in row.group(1), \
                f"{part}: the README says {row.group(1)!r}, but no shipped test checks it"


@pytest.mark.parametrize("script", ["retrain", "classify", "detect"])
def test_each_problem_2_script_parses_its_command_line_before_tensorflow(script):
    """The reference's (so the starter's) scripts answer --help and a mistyped option in a
    fraction of a second: `if __name__ == "__main__": <script>_args()` comes before `import utils`
    (which loads TensorFlow). The shipped test of the same (test_help_answers_before_tensorflow_loads)
    skips a submission's older copy; this one cannot skip."""
    from grader.layout import REPO_ROOT
    tree = ast.parse((REPO_ROOT / "Problem_2" / f"{script}.py").read_text(encoding="utf-8"))
    first_utils = next(i for i, n in enumerate(tree.body) if isinstance(n, ast.Import)
                       and any(a.name == "utils" for a in n.names))
    early = [ast.unparse(n) for n in tree.body[:first_utils] if isinstance(n, ast.If)]
    assert any("__name__ == '__main__'" in e and f"{script}_args()" in e for e in early), \
        f"{script}.py must parse its arguments before `import utils` loads TensorFlow"
