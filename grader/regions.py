"""The graded regions of a file: between the markers

    ######### Your code starts here #########
    # Problem 1 (ii): ...        <- the part label, then hints (comment lines)
    ...                          <- the reference's code (instructors) or the student's
    ######### Your code ends here #########

Instructors' files (the reference) must be exact: find_regions() checks every marker and label.
Students' files are read leniently: students delete the hint comments (the label with them),
add their own comments and blank lines, or break a marker. locate() finds the regions they
kept by their markers, and match() pairs each with the reference's region by position: the
function or method that encloses it and its order there. The label, where it survived, is a
cross-check. splice() then builds the file a part is graded with: the submission's regions of
that part, the reference's regions of every other part, each region on its own, so a region
that cannot be matched costs only that region's independence, never the whole file's.
"""
from __future__ import annotations

import ast
import builtins
import re
from dataclasses import dataclass

from grader.layout import END, LABEL_RE, START, part_label  # noqa: F401  (the markers live in layout)
from grader import source
_MARKER_WORDS = (START.strip("#").strip(), END.strip("#").strip())


class RegionError(ValueError):
    """An instructor's file whose regions are malformed (the starter cannot be cut from it)."""


@dataclass
class Region:
    start: int            # 0-based index of the start marker line
    end: int              # 0-based index of the end marker line
    indent: str
    label: str | None     # "Problem 1 (ii)"; None where the student deleted it
    where: str | None     # "SVM.call", "svm.train_step", ... (the enclosing functions)
    can_raise: bool = True

    @property
    def message(self) -> str:
        return f"{self.label}: implement {self.where}"

    def describe(self) -> str:
        return f"{self.label or 'the region'} in {self.where or 'its function'}"


def _indent(line: str) -> str:
    return line[: len(line) - len(line.lstrip())]


def _label(lines: list[str]) -> str | None:
    return next((m.group(1) for m in map(LABEL_RE.match, lines) if m), None)


def _scopes_ast(tree: ast.AST, lineno: int) -> list[ast.AST]:
    """The classes / functions containing 1-based line `lineno`, outermost first."""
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


_DEF_RE = re.compile(r"^\s*(?:async\s+def|def|class)\s+([A-Za-z_]\w*)")


def _scopes_text(lines: list[str], index: int) -> list[tuple[str, bool]]:
    """(name, is_function) of the def/class lines enclosing line `index`, found by indentation:
    for a file that does not parse (a syntax error in some region)."""
    found, limit = [], len(_indent(lines[index]).expandtabs())
    for i in range(index - 1, -1, -1):
        s = lines[i].strip()
        if not s or s.startswith("#"):
            continue
        width = len(_indent(lines[i]).expandtabs())
        if width < limit:
            m = _DEF_RE.match(lines[i])
            if m:
                found.append((m.group(1), not lines[i].lstrip().startswith("class")))
            limit = width
            if width == 0:
                break
    return found[::-1]


def _where(text: str, lines: list[str], starts: list[int]) -> list[tuple[str | None, bool]]:
    """(enclosing names joined by '.', inside a function?) for each 0-based line in `starts`."""
    try:
        tree = ast.parse(text)
    except SyntaxError:
        tree = None
    out = []
    for s in starts:
        if tree is not None:
            scopes = _scopes_ast(tree, s + 1)
            names = [n.name for n in scopes]
            in_function = any(isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) for n in scopes)
        else:
            scopes = _scopes_text(lines, s)
            names = [n for n, _ in scopes]
            in_function = any(f for _, f in scopes)
        out.append((".".join(names) or None, in_function))
    return out


def find_regions(text: str, filename: str = "<file>") -> list[Region]:
    """The regions of an instructor's file; RegionError on anything malformed."""
    lines = source.lines(text)
    spans, start = [], None
    for i, line in enumerate(lines):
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
        elif any(w in s for w in _MARKER_WORDS):
            raise RegionError(f"{filename}:{i + 1}: malformed region marker: {s!r}")
    if start is not None:
        raise RegionError(f"{filename}:{start + 1}: region never ends")
    if spans:
        ast.parse(text, filename)  # a SyntaxError is the instructor's to fix
    regions = []
    for (start, end), (where, in_function) in zip(spans, _where(text, lines, [s for s, _ in spans])):
        label = _label(lines[start + 1:end])
        if label is None:
            raise RegionError(f"{filename}:{start + 1}: region has no '# Problem N (part):' label "
                              "as a comment line")
        if not in_function:
            raise RegionError(f"{filename}:{start + 1}: region is not inside a function")
        regions.append(Region(start, end, _indent(lines[start]), label, where))
    return regions


def locate(text: str) -> tuple[list[Region], list[str]]:
    """The regions of a student's file, leniently: (regions, problems found on the way).

    A start marker is paired with the next end marker; a start with no end before the next
    start, or an end with no start, is left out (and named in the problems)."""
    lines = source.lines(text)
    spans, problems, start = [], [], None
    for i, line in enumerate(lines):
        s = line.strip()
        if s == START:
            if start is not None:
                problems.append(f"line {start + 1}: a region start marker has no end marker")
            start = i
        elif s == END:
            if start is None:
                problems.append(f"line {i + 1}: a region end marker has no start marker")
            else:
                spans.append((start, i))
                start = None
    if start is not None:
        problems.append(f"line {start + 1}: a region start marker has no end marker")
    wheres = _where(text, lines, [s for s, _ in spans])
    regions = [Region(s, e, _indent(lines[s]), _label(lines[s + 1:e]), where)
               for (s, e), (where, _) in zip(spans, wheres)]
    return regions, problems


def match(ref: list[Region], sub: list[Region]) -> tuple[dict[int, int], dict[int, str]]:
    """Pair reference regions with the submission's: ({ref index: sub index}, {ref index: why
    not matched}). Regions pair by enclosing function and their order inside it; where the
    counts in a function differ, by label; a label that names another part than the position's
    leaves the region unmatched."""
    pairs, why = {}, {}
    by_where_ref, by_where_sub = {}, {}
    for i, r in enumerate(ref):
        by_where_ref.setdefault(r.where, []).append(i)
    for j, s in enumerate(sub):
        by_where_sub.setdefault(s.where, []).append(j)
    for where, ref_ids in by_where_ref.items():
        sub_ids = by_where_sub.get(where, [])
        if len(sub_ids) == len(ref_ids):
            candidates = list(zip(ref_ids, sub_ids))
        else:  # a region's markers are gone here: the labels that survived decide
            candidates = []
            for i in ref_ids:
                same = [j for j in sub_ids if sub[j].label == ref[i].label]
                if len(same) == 1 and sum(ref[k].label == ref[i].label for k in ref_ids) == 1:
                    candidates.append((i, same[0]))
        for i, j in candidates:
            if sub[j].label is not None and sub[j].label != ref[i].label:
                why[i] = (f"the region in {where} is labelled {sub[j].label}, "
                          f"but at that place the handout's region is {ref[i].label}")
            else:
                pairs[i] = j
        for i in ref_ids:
            if i not in pairs and i not in why:
                if not sub_ids:
                    why[i] = (f"no region markers in {where}" if where else "no region markers found")
                else:
                    why[i] = (f"{len(sub_ids)} region(s) in {where} where the handout has "
                              f"{len(ref_ids)}, and the labels do not tell them apart")
    return pairs, why


# ---- names a region reads and binds (which other regions a part's code needs) ----------------

def _region_tree(lines: list[str], region: Region) -> ast.AST | None:
    """A region's code parsed on its own (None where it does not parse alone)."""
    body = lines[region.start + 1:region.end]
    try:  # under an `if` at the region's own indent: continuation lines may sit anywhere
        return ast.parse("if 1:\n" + "\n".join(body) + "\n") if region.indent else ast.parse("\n".join(body))
    except SyntaxError:
        return None


def _bound(tree: ast.AST) -> set[str]:
    """Every name the code binds, in any scope."""
    names = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.Name) and not isinstance(n.ctx, ast.Load):
            names.add(n.id)
        elif isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(n.name)
        elif isinstance(n, (ast.Import, ast.ImportFrom)):
            names |= {(a.asname or a.name).split(".")[0] for a in n.names}
        elif isinstance(n, ast.arg):
            names.add(n.arg)
        elif isinstance(n, ast.ExceptHandler) and n.name:
            names.add(n.name)
        elif isinstance(n, (ast.Global, ast.Nonlocal)):
            names |= set(n.names)
        elif isinstance(n, (ast.MatchAs, ast.MatchStar)) and n.name:
            names.add(n.name)
    return names


def _read(tree: ast.AST) -> set[str]:
    """The names the code reads that it does not bind itself."""
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)} - _bound(tree)


def _sees(reader: Region, binder: Region) -> bool:
    """Whether a name bound in `binder` can reach code in `reader` (same function, or an
    enclosing one)."""
    if reader.where is None or binder.where is None:
        return True
    return reader.where == binder.where or reader.where.startswith(binder.where + ".")


def _own_needed(sub_text: str, sub_regions: list[Region], replace: dict, build) -> dict[int, set[str]]:
    """{submission region index: names}: the regions of other parts the part's code needs as the
    submission wrote them, because it reads a name that only they bind. Such a name is bound
    nowhere in the spliced build (there it is a NameError) and by the submission's region in
    the same function; what the needed region reads counts too, until nothing changes."""
    sub_lines = source.lines(sub_text)
    trees = {j: _region_tree(sub_lines, r) for j, r in enumerate(sub_regions)}
    keep: dict[int, set[str]] = {}
    while True:
        try:
            built = ast.parse(build({j: r for j, r in replace.items() if j not in keep}))
        except SyntaxError:
            return keep
        missing = set()
        for j, tree in trees.items():  # the code the build holds as submitted
            if tree is not None and (j not in replace or j in keep):
                missing |= {(name, j) for name in _read(tree)}
        bound = _bound(built) | set(dir(builtins))
        found = False
        for j in sorted(replace):
            if j in keep or trees[j] is None:
                continue
            names = {n for n, reader in missing if n not in bound and n in _bound(trees[j])
                     and _sees(sub_regions[reader], sub_regions[j])}
            if names:
                keep[j] = names
                found = True
        if not found:
            return keep


def splice(sub_text: str, ref_text: str, part: str, filename: str = "<file>"):
    """The text a part's worker imports: the submission's `sub_text` with each region of
    another part replaced by the reference's (re-indented to the submission's indent).

    Where the part's code reads a name that only the submission's own region of another part
    binds (the reference's region does not: the spliced file would fail with a NameError), that
    region stays the submission's, and a note says which and why.

    Returns (text, origin, notes): origin[i] is the submission's 1-based line number of line
    i + 1 of the text, or the label of the reference region it came from; notes name every
    region of another part that could not be found or was kept (the submission's own code
    stays there)."""
    ref_regions = find_regions(ref_text, filename)
    sub_regions, problems = locate(sub_text)
    pairs, why = match(ref_regions, sub_regions)
    label = part_label(part)
    replace = {pairs[i]: ref_regions[i] for i in pairs if ref_regions[i].label != label}
    notes = [f"{filename}: {ref_regions[i].describe()} could not be found ({why[i]}); the "
             "other parts' tests run your own code there, so a mistake in it may cost them points"
             for i in sorted(why) if ref_regions[i].label != label]
    if notes and problems:
        notes.append(f"{filename}: " + "; ".join(problems))
    sub_lines, ref_lines = source.lines(sub_text), source.lines(ref_text)
    keep = _own_needed(sub_text, sub_regions, replace,
                       lambda rep: _build(sub_text, sub_lines, ref_lines, sub_regions, rep)[0])
    for j, names in sorted(keep.items()):
        r = replace.pop(j)
        notes.append(f"{filename}: your {label} uses {', '.join(sorted(names))}, which only your own "
                     f"{r.describe()} defines (the handout's region names it otherwise): {label} is "
                     f"graded with your {r.label} there, so a mistake in it may cost {label} points too")
    text, origin = _build(sub_text, sub_lines, ref_lines, sub_regions, replace)
    return text, origin, notes


def transplant(sub_text: str, ref_text: str, part: str, filename: str = "<file>"):
    """The reference's `ref_text` with the submission's regions of `part` in place of its own:
    every line around them (the given code, the other parts' regions) is the repository's. For
    an end-to-end check of one part's code inside the given program, which a submission's own
    edits of the given code must not stand in for.

    Returns (text, origin, notes): origin[i] is the submission's 1-based line number of line
    i + 1, or "given" for a line of the repository's. text is None, and a note says why, where a
    region of the part cannot be found (the caller then runs the submission's whole file, as the
    part's own tests do). A name the part's code reads that only the submission's own code
    binds (a helper of its own) comes along as its top-level definition, unless that also
    rebinds a name of the given code: then a note says so."""
    label = part_label(part)
    ref_regions = find_regions(ref_text, filename)
    sub_regions, _ = locate(sub_text)
    pairs, why = match(ref_regions, sub_regions)
    mine = [i for i, r in enumerate(ref_regions) if r.label == label]
    if not mine:                         # nothing of the part in this file: it runs as handed in
        return None, None, []
    lost = [i for i in mine if i not in pairs]
    if lost:
        return None, None, [f"{filename}: {ref_regions[i].describe()} could not be found ({why[i]}); "
                            f"{label}'s end-to-end check runs your whole file" for i in lost]
    sub_lines, ref_lines = source.lines(sub_text), source.lines(ref_text)
    out, origin, pos = [], [], 0
    for i in mine:
        r, s = ref_regions[i], sub_regions[pairs[i]]
        out += ref_lines[pos:r.start]
        origin += ["given"] * (r.start - pos)
        for k in range(s.start, s.end + 1):
            line = sub_lines[k]
            out.append(r.indent + line[len(s.indent):] if line.startswith(s.indent) else line)
            origin.append(k + 1)
        pos = r.end + 1
    out += ref_lines[pos:]
    origin += ["given"] * (len(ref_lines) - pos)
    text = "\n".join(out) + ("\n" if ref_text.endswith("\n") else "")
    try:
        bound = _bound(ast.parse(text)) | set(dir(builtins))
        tops = ast.parse(sub_text).body
    except SyntaxError:
        return text, origin, []          # the part's code does not parse: its checks say so
    # Names the part's code reads that only the submission's own code binds: its module-level
    # definitions of them (helpers of its own, and what they read in turn) go at the file's end,
    # where they are bound before any function of the file runs.
    trees = [_region_tree(sub_lines, sub_regions[pairs[i]]) for i in mine]
    needed = set().union(*(_read(t) for t in trees if t is not None)) - bound
    given = set().union(*(_bound(n) for n in ast.parse(text).body))
    taken: list[ast.stmt] = []
    while needed:
        # never a statement that also rebinds a name of the given code (`K, train = 1, fake`)
        new = [n for n in tops if n not in taken and _bound(n) & needed and not _bound(n) & given]
        if not new:
            break
        taken += new
        bound |= set().union(*(_bound(n) for n in new))
        needed = (needed | set().union(*(_read(n) for n in new))) - bound
    own = set().union(*(_bound(n) for n in tops)) if tops else set()
    notes = []
    if needed & own:   # bound by the submission, but only inside the given code or with a name of it
        notes.append(f"{filename}: your {label} uses {', '.join(sorted(needed & own))}, which your own "
                     f"code outside its regions defines where the given code is: {label}'s end-to-end "
                     "check runs the given code without it (define it at the top level of the file, "
                     "on its own)")
    at = next((k for k, line in enumerate(out) if line.startswith("if __name__")), len(out))
    for node in sorted(taken, key=lambda n: n.lineno, reverse=True):
        first = min([node.lineno] + [d.lineno for d in getattr(node, "decorator_list", [])])
        out[at:at] = sub_lines[first - 1:node.end_lineno] + ["", ""]
        origin[at:at] = list(range(first, node.end_lineno + 1)) + ["given", "given"]
    text = "\n".join(out) + ("\n" if ref_text.endswith("\n") else "")
    return text, origin, notes


def _build(sub_text, sub_lines, ref_lines, sub_regions, replace):
    out, origin, pos = [], [], 0
    for j in sorted(replace):
        s, r = sub_regions[j], replace[j]
        out += sub_lines[pos:s.start]
        origin += range(pos + 1, s.start + 1)
        for line in ref_lines[r.start:r.end + 1]:
            out.append(s.indent + line[len(r.indent):] if line.startswith(r.indent) else line)
            origin.append(r.label)
        pos = s.end + 1
    out += sub_lines[pos:]
    origin += range(pos + 1, len(sub_lines) + 1)
    return "\n".join(out) + ("\n" if sub_text.endswith("\n") else ""), origin


# ---- the starter kit -------------------------------------------------------------------------

def _is_code(line: str) -> bool:
    s = line.strip()
    return bool(s) and not s.startswith("#")


def strip_source(text: str, filename: str = "<file>") -> tuple[str, list[Region]]:
    """The starter version of an instructor's file: each region keeps its comment lines and
    loses its code; where a statement may stand, it raises NotImplementedError naming the part."""
    regions = find_regions(text, filename)
    lines = source.lines(text)
    out, pos = [], 0
    for r in regions:
        out += lines[pos:r.start + 1]
        out += [ln for ln in lines[r.start + 1:r.end] if not _is_code(ln)]
        out.append(f'{r.indent}raise NotImplementedError("{r.message}")')
        out.append(lines[r.end])
        pos = r.end + 1
    out += lines[pos:]
    # Try each raise; drop the ones that do not parse (regions inside expressions).
    for _ in regions:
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
    lines = source.lines(text)
    return [lines[k].strip() for r in find_regions(text, filename)
            for k in range(r.start + 1, r.end) if _is_code(lines[k])]


def region_comment(text: str, region: Region) -> list[str]:
    """The label comment of a region, as lines of text without '#'."""
    body = source.lines(text)[region.start + 1:region.end]
    k = next(i for i, ln in enumerate(body) if LABEL_RE.match(ln))
    comment = []
    for ln in body[k:]:
        if not ln.strip().startswith("#"):
            break
        comment.append(ln.strip().lstrip("#").strip())
    return comment
