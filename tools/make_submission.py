"""Pack your solution for Gradescope.

    python tools/make_submission.py            # writes submission.zip in the kit's root

The zip holds the Problem folders' code and notebook (no data, no trained models, no
plots), laid out as the kit is, as the graders' copy of the kit expects.
"""
import argparse
import ast
import py_compile
import re
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The files you fill in (the course's grader reads the same list).
GRADED = ["Problem_1/svm_tf.py", "Problem_2/retrain.py", "Problem_2/classify.py",
          "Problem_2/detect.py", "Problem_3/A2C.py"]
STUB = re.compile(r'raise NotImplementedError\("(Problem \d+ \([ivxlc]+\)[^"]*)"\)')


def check(root: Path) -> list[str]:
    """Problems a grader would hit: missing or broken graded files, parts left to do."""
    notes = []
    for rel in GRADED:
        path = root / rel
        if not path.is_file():
            notes.append(f"{rel} is missing")
            continue
        try:
            py_compile.compile(str(path), doraise=True, cfile=None)
        except py_compile.PyCompileError as exc:
            notes.append(f"{rel} does not compile: {exc.msg.strip()}")
        text = path.read_text(encoding="utf-8")
        for m in STUB.finditer(text):
            notes.append(f"{rel}: still a stub: {m.group(1)}")
        if rel == "Problem_1/svm_tf.py":
            notes += svm_params_notes(rel, text)
    return notes


def svm_params_notes(rel: str, text: str) -> list[str]:
    """svm()'s params dict must set 'lr' and 'lam' (part ii): the starter leaves them out."""
    try:
        tree = ast.parse(text)
    except SyntaxError:
        return []  # reported as "does not compile"
    for func in ast.walk(tree):
        if isinstance(func, ast.FunctionDef) and func.name == "svm":
            for node in ast.walk(func):
                if isinstance(node, ast.Assign) and isinstance(node.value, ast.Dict) and any(
                        isinstance(t, ast.Name) and t.id == "params" for t in node.targets):
                    keys = {k.value for k in node.value.keys if isinstance(k, ast.Constant)}
                    missing = [k for k in ("lr", "lam") if k not in keys]
                    if missing:
                        return [f"{rel}: Problem 1 (ii): svm()'s params dict does not set "
                                f"{', '.join(repr(k) for k in missing)} (choose the hyperparameters)"]
                    return []
    return [f"{rel}: Problem 1 (ii): no `params = {{...}}` dict found in svm()"]


def main(argv=None):
    parser = argparse.ArgumentParser(description="Pack your solution for Gradescope.")
    parser.add_argument("-o", "--out", default=str(ROOT / "submission.zip"), metavar="FILE",
                        help="zip file to write (default: submission.zip in the kit's folder)")
    args = parser.parse_args(argv)
    for note in check(ROOT):
        print(f"warning: {note}", file=sys.stderr)
    files = [p for n in (1, 2, 3) for p in sorted((ROOT / f"Problem_{n}").glob("*"))
             if p.is_file() and p.suffix in {".py", ".ipynb"}]
    with zipfile.ZipFile(args.out, "w", zipfile.ZIP_DEFLATED) as zf:
        for p in files:
            zf.write(p, p.relative_to(ROOT))
    print(f"Wrote {args.out} ({len(files)} files). Upload it to Gradescope.")


if __name__ == "__main__":
    main()
