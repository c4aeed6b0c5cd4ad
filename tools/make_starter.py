"""Write the student starter kit from the reference solution kept in this repository.

    python tools/make_starter.py --out build/starter [--zip build/starter.zip]

Every graded region, between the original markers

    ######### Your code starts here #########
    ######### Your code ends here #########

keeps its comment lines (the part label and the hints) and loses every other line.
Where the region is a statement inside a function, it gets
``raise NotImplementedError("Problem N (part): implement <function>")`` so that running
unfinished code says which part to do. A region that cannot hold a statement (inside a
dict literal, say) is only emptied: the given code after it must check and raise.
Grader-only tests (``tests/**/test_*_grading.py``) and the instructor tools stay behind.
"""
from __future__ import annotations

import argparse
import ast
import json
import re
import shutil
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
START = "######### Your code starts here #########"
END = "######### Your code ends here #########"
LABEL_RE = re.compile(r"^\s*#\s*(Problem \d+ \([ivxlc]+\))")

# What a student gets: the Problem folders, the shipped tests and the submission tool.
TOP_LEVEL = ["Problem_1", "Problem_2", "Problem_3", "tests", "tools", "README.md",
             "requirements.txt", "pyproject.toml", ".gitignore"]
INSTRUCTOR_ONLY = ["tools/make_starter.py", "tools/check_platforms.py", "tools/starter_README.md",
                   "tools/bench", "tests/tools", "tools/gate.py", "tests/gate", "tools/sweep",
                   "tools/hostile.py", "tests/hostile",   # the hostile-submission suite (attack code)
                   # graders' tools: the grading command, batch grading, the Gradescope autograder
                   "tools/grade.py", "tools/grade_all.py", "tools/make_autograder.py", "tools/autograder"]
# Students get their own README (setup, data, commands, self-checks, submission), not this repository's.
STUDENT_README = REPO_ROOT / "tools" / "starter_README.md"
PART_MARK_RE = re.compile(r"""mark\.part\(\s*["'](\d+)\.([ivxlc]+)["']""")


class RegionError(ValueError):
    pass


@dataclass
class Region:
    start: int          # 0-based index of the start marker line
    end: int            # 0-based index of the end marker line
    indent: str
    label: str          # "Problem 1 (ii)"
    where: str          # "SVM.call", "svm.train_step", ...
    can_raise: bool = True

    @property
    def message(self) -> str:
        return f"{self.label}: implement {self.where}"


def _enclosing_functions(tree: ast.AST, lineno: int) -> list[str]:
    """Names of the classes/functions containing 1-based line `lineno`, outermost first."""
    path, node = [], tree
    while True:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) \
                    and child.lineno <= lineno <= child.end_lineno:
                path.append(child)
                node = child
                break
        else:
            return path


def find_regions(text: str, filename: str = "<file>") -> list[Region]:
    lines = text.splitlines()
    spans, start = [], None
    for i, line in enumerate(lines):  # markers first: they need not parse
        s = line.strip()
        if s == START:
            if start is not None:
                raise RegionError(f"{filename}:{i + 1}: region starts inside the region of line {start + 1}")
            start = i
        elif s == END:
            if start is None:
                raise RegionError(f"{filename}:{i + 1}: region end without a start")
            spans.append((start, i))
            start = None
        elif START.strip("#").strip() in s or END.strip("#").strip() in s:
            raise RegionError(f"{filename}:{i + 1}: malformed region marker: {s!r}")
    if start is not None:
        raise RegionError(f"{filename}:{start + 1}: region never ends")
    tree = ast.parse(text, filename) if spans else None
    regions = []
    for start, end in spans:
        body = lines[start + 1:end]
        label = next((m.group(1) for m in map(LABEL_RE.match, body) if m), None)
        if label is None:
            raise RegionError(f"{filename}:{start + 1}: region has no '# Problem N (part):' label "
                              "as a comment line")
        scopes = _enclosing_functions(tree, start + 1)
        if not any(isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) for n in scopes):
            raise RegionError(f"{filename}:{start + 1}: region is not inside a function")
        indent = lines[start][: len(lines[start]) - len(lines[start].lstrip())]
        regions.append(Region(start, end, indent, label, ".".join(n.name for n in scopes)))
    return regions


def _is_code(line: str) -> bool:
    s = line.strip()
    return bool(s) and not s.startswith("#")


def strip_source(text: str, filename: str = "<file>") -> tuple[str, list[Region]]:
    """The starter version of a source file, and its regions."""
    regions = find_regions(text, filename)
    lines = text.splitlines()
    out, pos = [], 0
    for r in regions:
        out += lines[pos:r.start + 1]
        out += [ln for ln in lines[r.start + 1:r.end] if not _is_code(ln)]
        out.append(f'{r.indent}raise NotImplementedError("{r.message}")')
        out.append(lines[r.end])
        pos = r.end + 1
    out += lines[pos:]
    # Try each raise; drop the ones that do not parse (regions inside expressions).
    for r in regions:
        try:
            ast.parse("\n".join(out) + "\n", filename)
            break
        except SyntaxError as exc:
            bad = exc.lineno - 1 if exc.lineno else -1
            if 0 <= bad < len(out) and out[bad].strip().startswith("raise NotImplementedError("):
                del out[bad]
            elif 0 <= bad - 1 < len(out) and out[bad - 1].strip().startswith("raise NotImplementedError("):
                del out[bad - 1]
            else:
                raise RegionError(f"{filename}: the starter version does not parse: {exc}") from None
    result = "\n".join(out) + ("\n" if text.endswith("\n") else "")
    try:
        ast.parse(result, filename)
    except SyntaxError as exc:
        raise RegionError(f"{filename}: the starter version does not parse: {exc}") from None
    for r in regions:
        r.can_raise = f'raise NotImplementedError("{r.message}")' in result
    return result, regions


def solution_lines(text: str, filename: str = "<file>") -> list[str]:
    """The stripped code lines of every region: what must not reach the starter kit."""
    lines = text.splitlines()
    return [lines[k].strip() for r in find_regions(text, filename)
            for k in range(r.start + 1, r.end) if _is_code(lines[k])]


def kit_files(repo: Path = REPO_ROOT) -> list[Path]:
    """Files of the repository that go to students, relative to repo."""
    try:
        listed = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=repo,
                                capture_output=True, text=True, check=True).stdout.split("\n")
        files = [Path(p) for p in listed if p and (repo / p).is_file()]
    except (OSError, subprocess.CalledProcessError):  # not a git checkout
        files = [p.relative_to(repo) for p in repo.rglob("*") if p.is_file()]
    keep = []
    for rel in files:
        parts, posix = rel.parts, rel.as_posix()
        if parts[0] not in TOP_LEVEL or "__pycache__" in parts or rel.suffix in {".pyc", ".npz"}:
            continue
        if any(posix == p or posix.startswith(p + "/") for p in INSTRUCTOR_ONLY):
            continue
        if parts[0] == "tests" and rel.name.endswith("_grading.py"):
            continue
        keep.append(rel)
    return sorted(keep)


def write_starter(out: Path, repo: Path = REPO_ROOT) -> dict:
    """Write the starter kit to `out`; returns {relative path: [region messages]}."""
    out = Path(out)
    if out.exists():
        shutil.rmtree(out)
    report = {}
    for rel in kit_files(repo):
        src, dst = repo / rel, out / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        if rel.suffix == ".py":
            text = src.read_text(encoding="utf-8")
            if START in text:
                text, regions = strip_source(text, rel.as_posix())
                report[rel.as_posix()] = [r.message + ("" if r.can_raise else " (no raise)")
                                          for r in regions]
            dst.write_text(text, encoding="utf-8")
        else:
            shutil.copy2(src, dst)
    (out / "README.md").write_text(student_readme(out, report), encoding="utf-8")
    return report


def _roman(numeral: str) -> int:
    values = {"i": 1, "v": 5, "x": 10, "l": 50, "c": 100}
    total = 0
    for ch, nxt in zip(numeral, numeral[1:] + " "):
        total += -values[ch] if values.get(nxt, 0) > values[ch] else values[ch]
    return total


def student_readme(out: Path, report: dict) -> str:
    """The starter's README: tools/starter_README.md with the parts table and what the shipped
    self-checks (the tests left in `out`) cover, counted from their part markers."""
    parts = {}  # "1.ii" -> (file, [what each region asks, from its label comment])
    for rel in report:
        text = (REPO_ROOT / rel).read_text(encoding="utf-8")
        lines = text.splitlines()
        for r in find_regions(text, rel):
            problem, roman = re.match(r"Problem (\d+) \(([ivxlc]+)\)", r.label).groups()
            body = lines[r.start + 1:r.end]
            k = next(i for i, ln in enumerate(body) if LABEL_RE.match(ln))
            comment = []
            for ln in body[k:]:  # the label comment runs until its first sentence ends
                if not ln.strip().startswith("#"):
                    break
                comment.append(ln.strip().lstrip("#").strip())
            label_text = " ".join(comment).split("):", 1)[1].strip()
            asks = re.split(r"\.\s+(?=[A-Z0-9])", label_text)[0].rstrip(".:")
            parts.setdefault(f"{problem}.{roman}", (Path(rel).name, []))[1].append(f"`{r.where}`: {asks}")
    checks = {}
    for test in sorted((out / "tests").rglob("test_*.py")):
        for problem, roman in PART_MARK_RE.findall(test.read_text(encoding="utf-8")):
            checks[f"{problem}.{roman}"] = checks.get(f"{problem}.{roman}", 0) + 1
    order = sorted(parts, key=lambda p: (int(p.split(".")[0]), _roman(p.split(".")[1])))
    parts_rows = "\n".join(f"| {p} | `{parts[p][0]}` | {'<br>'.join(parts[p][1])} |"
                           for p in order)
    check_rows = "\n".join(
        f"| {p} | {checks[p]} test{'s' if checks[p] > 1 else ''} |" if p in checks
        else f"| {p} | not checked here (graded by the course staff) |" for p in order)
    text = STUDENT_README.read_text(encoding="utf-8")
    return text.replace("{{PARTS}}", parts_rows).replace("{{SELF_CHECKS}}", check_rows)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=str(REPO_ROOT / "build" / "starter"),
                        help="folder to write the starter kit to (replaced; default: %(default)s)")
    parser.add_argument("--zip", default=None, help="also pack the kit into this .zip file")
    args = parser.parse_args(argv)
    out = Path(args.out).resolve()
    if out == REPO_ROOT or REPO_ROOT.is_relative_to(out):
        sys.exit(f"error: --out {out} would overwrite the repository")
    try:
        report = write_starter(out)
    except RegionError as exc:
        sys.exit(f"error: {exc}")
    for rel, messages in report.items():
        print(f"{rel}:")
        for m in messages:
            print(f"    {m}")
    print(f"Starter kit written to {out} ({sum(map(len, report.values()))} graded regions)")
    if args.zip:
        with zipfile.ZipFile(args.zip, "w", zipfile.ZIP_DEFLATED) as zf:
            for p in sorted(out.rglob("*")):
                if p.is_file():
                    zf.write(p, Path("CS237B_HW1") / p.relative_to(out))
        print(f"Zipped to {args.zip}")


if __name__ == "__main__":
    main()
