"""The grader package's shape: no import circles, no module reaching into another's private
names, and no history in its comments; no history in the student files' comments either."""
import ast
import json
import re
from pathlib import Path

from grader.layout import REPO_ROOT

PACKAGE = REPO_ROOT / "grader"


def modules() -> dict[str, ast.Module]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        name = ".".join(path.relative_to(REPO_ROOT).with_suffix("").parts).removesuffix(".__init__")
        out[name] = ast.parse(path.read_text(encoding="utf-8"))
    return out


def imports_of(tree: ast.Module, known) -> set[str]:
    """The grader modules a module imports (anywhere in it)."""
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("grader"):
            for alias in node.names:
                full = f"{node.module}.{alias.name}"
                found.add(full if full in known else node.module)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("grader")}
    return {m for m in found if m in known}


def test_no_import_circles():
    mods = modules()
    graph = {name: imports_of(tree, mods) - {name} for name, tree in mods.items()}
    graph = {name: {d for d in deps if d != "grader" and not name.startswith(d + ".")} for name, deps in graph.items()}
    state, cycles = {}, []

    def visit(node, path):
        state[node] = "open"
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == "open":
                cycles.append(" -> ".join(path[path.index(dep):] + [dep]) if dep in path else f"{node} -> {dep}")
            elif dep not in state:
                visit(dep, path + [dep])
        state[node] = "done"

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])
    assert not cycles, cycles


def test_the_worker_folder_stands_alone():
    """grader/sandbox/worker/ is copied into each worker as a folder (with tests/kitcore.py) and
    imported there on its own: the standard library, numpy, kitcore and itself, nothing else; and
    every module there is what the worker gets (the copy lists the folder, no list kept by hand)."""
    import sys

    from grader.sandbox import processes
    folder = PACKAGE / "sandbox" / "worker"
    allowed = set(sys.stdlib_module_names) | {"numpy", "kitcore", "grader", "__future__"}
    offences = []
    for path in sorted(folder.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                inside = name == "grader.sandbox.worker" or name.startswith("grader.sandbox.worker.")
                if name.split(".")[0] not in allowed or (name.startswith("grader") and not inside):
                    offences.append(f"{path.name}:{node.lineno} imports {name}")
    assert not offences, offences
    copied = {rel for rel in processes.RUNTIME_FILES if rel.startswith("grader/sandbox/worker/")}
    assert copied == {p.relative_to(REPO_ROOT).as_posix() for p in folder.glob("*.py")}
    assert "tests/kitcore.py" in processes.RUNTIME_FILES


def test_no_module_uses_another_modules_private_names():
    mods = modules()
    aliases_of = {}
    offences = []
    for name, tree in mods.items():
        aliases = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("grader"):
                for a in node.names:
                    if a.name.startswith("_") and a.name != "__future__":
                        offences.append(f"{name} imports {node.module}.{a.name}")
                    aliases[a.asname or a.name] = f"{node.module}.{a.name}"
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("grader"):
                        aliases[a.asname or a.name] = a.name
        aliases_of[name] = aliases
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                    and node.value.id in aliases and node.attr.startswith("_") and not node.attr.startswith("__"):
                offences.append(f"{name} uses {aliases[node.value.id]}.{node.attr}")
    assert not offences, offences


HISTORY = re.compile(r"\(issue \d+|issue \d+\b|[0-9a-f]{7,40}\b(?=.*commit)|\d\d:\d\d UTC|the original did")
# The student files are read against the handout, so what the code once was has no place there
# either: their comments and hints say why the code is as it is ("the original columns" of a
# data set stay fine).
STUDENT_HISTORY = re.compile(
    HISTORY.pattern + r"|\bthe original\b(?!\s+(?:columns?|images?|inputs?|data|pixels?|points?"
    r"|features?|size|shape|values?|order)\b)|\boriginal starter\b"
    r"|\bKeras 2\b|\bTF ?1\b|\bas before\b|\bno longer\b|\bpreviously\b|\bformerly\b"
    r"|\bused to be\b|\b(?:was|were) (?:removed|replaced|renamed)\b", re.IGNORECASE)


def history_lines(text: str, pattern: re.Pattern) -> list[int]:
    return [i for i, line in enumerate(text.splitlines(), 1) if pattern.search(line)]


def student_file_texts():
    """(name, text) of every .py file of Problem_*/ and of each cell of its notebooks."""
    for path in sorted(REPO_ROOT.glob("Problem_*/*")):
        name = path.relative_to(REPO_ROOT)
        if path.suffix == ".py":
            yield str(name), path.read_text(encoding="utf-8")
        elif path.suffix == ".ipynb":
            for n, cell in enumerate(json.loads(path.read_text(encoding="utf-8"))["cells"]):
                source = cell["source"]
                yield f"{name} cell {n}", source if isinstance(source, str) else "".join(source)


def test_comments_tell_why_not_history():
    found = [f"{p.relative_to(REPO_ROOT)}:{i}" for p in PACKAGE.rglob("*.py")
             for i in history_lines(p.read_text(encoding="utf-8"), HISTORY)]
    assert not found, found


def test_student_files_tell_why_not_history():
    texts = list(student_file_texts())
    assert any(name.endswith(".ipynb cell 0") for name, _ in texts), "no notebook found"
    found = [f"{name}:{i}" for name, text in texts for i in history_lines(text, STUDENT_HISTORY)]
    assert not found, found
