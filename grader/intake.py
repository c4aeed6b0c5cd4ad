"""A submission as handed in (a folder or a zip, any of the layouts students use) laid out as a
clean kit root of its graded files and the student's own modules, with notes on how each was found."""
from __future__ import annotations

import os
import re
import shutil
import zipfile
from pathlib import Path

from grader import layout, source
from grader.layout import GRADED, REPO_ROOT


MAX_FILE_BYTES = 5 * 2**20       # a graded .py file larger than this is not taken


MAX_UNZIPPED_BYTES = 500 * 2**20


MAX_ZIP_MEMBERS = 20000


MAX_HELPERS = 32                 # the student's own modules taken per problem


MAX_HELPER_BYTES = 8 * 2**20     # ... and their size in all


def _show(name: str) -> str:
    """A name of the submission's as a note shows it: control characters escaped (a folder
    named with ESC or a newline must not forge a line of the TA's terminal)."""
    return source.printable(name, keep="")


MAX_DEPTH = 3                    # folders a submission's kit layout may be nested in (a zip's top folder, ...)


PROBLEM_FOLDER = re.compile(r"problem[ _-]?(\d+)", re.IGNORECASE)


class SubmissionError(Exception):
    """The submission cannot be read at all (not a folder, not a zip)."""


def _safe_extract(zip_path: Path, dest: Path) -> list[str]:
    """Unpack the submission's zip; returns the members dropped for safety (absolute paths,
    climbing out with .., links). A zip that cannot be unpacked (a file and a folder of one
    name, a name too long for the file system, a damaged member) is the submission's error."""
    try:
        archive = zipfile.ZipFile(zip_path)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, NotImplementedError, RuntimeError) as exc:
        raise SubmissionError(f"{zip_path.name} is not a readable zip file ({exc})") from None
    with archive:
        members = archive.infolist()
        if len(members) > MAX_ZIP_MEMBERS:
            raise SubmissionError(f"{zip_path.name} holds {len(members)} files (more than {MAX_ZIP_MEMBERS})")
        if sum(m.file_size for m in members) > MAX_UNZIPPED_BYTES:
            raise SubmissionError(f"{zip_path.name} unpacks to more than {MAX_UNZIPPED_BYTES >> 20} MB")
        dest.mkdir(parents=True, exist_ok=True)
        dropped = []
        for m in members:
            name = m.filename.replace("\\", "/")
            parts = [p for p in name.split("/") if p not in ("", ".")]
            is_link = (m.external_attr >> 16) & 0o170000 == 0o120000
            if not parts or ".." in parts or name.startswith("/") or is_link or "\0" in name:
                dropped.append(name)          # no absolute paths, no climbing out, no links
                continue
            target = dest.joinpath(*parts)
            shown = _show(name if len(name) <= 80 else name[:60] + "..." + name[-17:])
            try:
                if m.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                with archive.open(m) as src, open(target, "wb") as out:
                    shutil.copyfileobj(src, out)
            except (FileExistsError, NotADirectoryError, IsADirectoryError):
                raise SubmissionError(f"{zip_path.name} cannot be unpacked: it holds a file and a folder "
                                      f"of the same name ({shown}); make the zip again from your folder") from None
            except OSError as exc:
                if exc.errno == getattr(__import__("errno"), "ENAMETOOLONG", -1):
                    raise SubmissionError(f"{zip_path.name} cannot be unpacked: the name {shown} is too "
                                          "long for a file system (at most 255 characters a name)") from None
                raise SubmissionError(f"{zip_path.name} cannot be unpacked: {shown} ({exc.strerror or exc})") from None
            except (zipfile.BadZipFile, RuntimeError, NotImplementedError, ValueError, EOFError) as exc:
                raise SubmissionError(f"{zip_path.name} cannot be unpacked: {shown} is damaged or "
                                      f"encrypted ({exc})") from None
        return dropped


def _ignored(path: Path) -> bool:
    return path.name.startswith((".", "__MACOSX", "__pycache__"))


def problem_of_folder(name: str) -> int | None:
    """The problem a folder is for, named as students write it: Problem_1, problem 1, Problem1,
    PROBLEM-1 (any case; "_", "-", a space or nothing before the number); None for others."""
    m = PROBLEM_FOLDER.fullmatch(name)
    return int(m.group(1)) if m else None


def _entries(folder: Path, links: set) -> list[Path]:
    """The folder's entries that discovery may look at: no ignored names, no links (recorded in
    `links`, never followed: a `Problem_1 -> ../../kit/Problem_1` would grade the reference)."""
    try:
        entries = sorted(folder.iterdir())
    except OSError:
        return []
    keep = []
    for p in entries:
        if _ignored(p):
            continue
        if p.is_symlink():
            links.add(p)
        else:
            keep.append(p)
    return keep


def _scan(base: Path, links: set) -> list[tuple[Path, Path, int | None]]:
    """Every .py file that may be a graded one: (file, the folder that plays the kit root, the
    problem of the file's Problem folder or None for a loose file), the kit root at most
    MAX_DEPTH folders below `base`."""
    found, todo = [], [(base, 0)]
    while todo:
        folder, depth = todo.pop(0)
        for p in _entries(folder, links):
            problem = problem_of_folder(p.name) if p.is_dir() else None
            if p.is_file() and p.suffix.lower() == ".py":
                found.append((p, folder, None))
            elif problem is not None:
                found += [(f, folder, problem) for f in _entries(p, links)
                          if f.is_file() and f.suffix.lower() == ".py"]
            elif p.is_dir() and depth < MAX_DEPTH:
                todo.append((p, depth + 1))
    return found


def _choose(base: Path, scanned) -> tuple[dict, list[tuple[int, str]]]:
    """{(problem, name): path} of the graded files, one per file, and (problem, note) on how
    each was found where it was not plainly Problem_N/name.py. Where two files could be one graded file the first by these rules is taken: its kit
    root holds more of the graded files, it is nested less deeply, it is in a Problem folder
    (not loose), its folder is named Problem_N exactly, its name is spelled exactly, then by path."""
    lower = {(p, n.lower()): n for p in GRADED for n in GRADED[p]}
    loose = {n.lower(): (p, n) for p in GRADED for n in GRADED[p]}  # graded names are unique
    cands: dict[tuple, list] = {}
    for path, root, problem in scanned:
        stem = path.name[:-3].lower()
        key = (problem, lower[(problem, stem)]) if (problem, stem) in lower else \
            loose.get(stem) if problem is None else None
        if key is not None:
            cands.setdefault(key, []).append((path, root, problem is not None))
    held: dict[Path, int] = {}
    for key, found in cands.items():
        for root in {r for _, r, _ in found}:
            held[root] = held.get(root, 0) + 1
    why = ("its folder holds more of the graded files", "it is nested less deeply",
           "a file in a Problem folder comes before a loose one", "its folder is named exactly so",
           "its name is spelled exactly so", "it comes first by path")

    def rank(c, key):
        path, root, in_folder = c
        return (-held[root], len(root.relative_to(base).parts), not in_folder,
                path.parent.name != f"Problem_{key[0]}", path.name != f"{key[1]}.py",
                path.relative_to(base).as_posix())

    files, notes = {}, []
    for key in sorted(cands):
        problem, name = key
        rel = f"Problem_{problem}/{name}.py"
        ordered = sorted(cands[key], key=lambda c: rank(c, key))
        path, root, in_folder = ordered[0]
        files[key] = path
        shown = _show(path.relative_to(base).as_posix())
        if len(ordered) > 1:
            first, second = rank(ordered[0], key), rank(ordered[1], key)
            reason = why[next(i for i in range(len(first)) if first[i] != second[i])]
            others = ", ".join(_show(c[0].relative_to(base).as_posix()) for c in ordered[1:])
            notes.append((problem, f"{rel}: took {shown}, not {others} ({reason})"))
        odd = []
        if not in_folder:
            odd.append("a loose file")
        elif path.parent.name != f"Problem_{problem}":
            odd.append(f"its folder is named {path.parent.name!r}, not Problem_{problem}")
        if path.name != f"{name}.py":
            odd.append(f"its name is spelled {path.name}, not {name}.py")
        depth = len(root.relative_to(base).parts)
        if depth:
            odd.append(f"nested {depth} folder{'s' * (depth > 1)} deep, in {_show(root.relative_to(base).as_posix())}/")
        if odd:
            notes.append((problem, f"{shown} graded as {rel} ({'; '.join(odd)})"))
    return files, notes


def discover(submission: Path, work: Path, problems=GRADED) -> tuple[Path, list[str]]:
    """Lay out a clean kit root under work/kit from the submission; returns (root, notes).

    The root always has Problem_1..3 folders, holding only the graded files found; a missing
    one is left out, so the harness fails its tests by name ("... not found").
    """
    notes = []
    submission = Path(submission)
    if submission.is_file() and (submission.suffix.lower() == ".zip" or zipfile.is_zipfile(submission)):
        base = work / "unpacked"
        dropped = _safe_extract(submission, base)
        if dropped:
            shown = ", ".join(_show(d if len(d) <= 80 else d[:77] + "...") for d in dropped[:10])
            notes.append(f"{len(dropped)} member(s) of {submission.name} were not unpacked (an absolute "
                         f"path, a path out of the zip with .., or a link): {shown}"
                         + (" ..." if len(dropped) > 10 else ""))
    elif submission.is_dir():
        base = submission.resolve()   # the folder named (a link the grader was given is fine)
    elif submission.exists():
        raise SubmissionError(f"{submission.name} is neither a folder nor a .zip file")
    else:
        raise SubmissionError(f"{submission} does not exist")

    links: set = set()
    files, found = _choose(base, _scan(base, links))
    if not files:
        # An upload that is a folder holding one zip (e.g. submission.zip, not unpacked).
        zips = [p for p in base.iterdir() if p.suffix.lower() == ".zip" and p.is_file() and not p.is_symlink()]
        if len(zips) == 1 and base != work / "unpacked":
            notes.append(f"unpacked {_show(zips[0].name)}")
            kit, more = discover(zips[0], work, problems)
            return kit, notes + more
    for link in sorted(links):
        notes.append(f"{_show(str(link.relative_to(base)))} is a link (a symlink) and was not followed: only files "
                     "inside the submission are graded")
    notes += [n for problem, n in found if problem in problems]
    kit = work / "kit"
    for problem in GRADED:
        (kit / f"Problem_{problem}").mkdir(parents=True, exist_ok=True)
    for problem in problems:
        for name in GRADED[problem]:
            rel = f"Problem_{problem}/{name}.py"
            path = files.get((problem, name))
            if path is None:
                notes.append(f"{rel} is not in the submission: its parts get zero")
            elif path.stat().st_size > MAX_FILE_BYTES:
                notes.append(f"{rel} is larger than {MAX_FILE_BYTES >> 20} MB and was not graded")
            else:
                _copy_in(path, kit / rel)
        notes += _take_helpers(problem, files, base, kit)
    return kit, notes


def _take_helpers(problem: int, files: dict, base: Path, kit: Path) -> list[str]:
    """Copy the student's own modules (other .py files of the Problem folders the problem's
    graded files were taken from) into the kit root; returns the notes on them. A file named
    like one of the kit's (a student's own utils.py) is not taken: the kit's is used."""
    notes, candidates = [], {}
    folders = sorted({p.parent for (n, _), p in files.items() if n == problem and problem_of_folder(p.parent.name)})
    for folder in folders:
        for path in _entries(folder, set()):   # links: already noted by the scan
            name, shown = path.stem, _show(path.relative_to(base).as_posix())
            if not path.is_file() or path.suffix != ".py" or path in files.values():
                continue
            given = next((g for g in layout.GIVEN[problem] if g.lower() == name.lower()), None)
            if given is not None:
                kit_file = REPO_ROOT / layout.rel_path(problem, given)
                if kit_file.is_file() and path.read_bytes() != kit_file.read_bytes():
                    notes.append(f"{shown} is not taken: Problem {problem} has a given file of that name, and "
                                 f"the kit's own {given}.py is used (put your code in a module of another name)")
            elif name.isidentifier() and name.lower() not in layout.KIT_TOOLS and (why := layout.helper_refusal(name)):
                notes.append(f"{shown} is not taken: {why} ({name}), and a module of "
                             "your own may not stand in for it: rename your file if your code imports it")
            elif not layout.is_helper(problem, name) or name in candidates:
                continue
            elif path.stat().st_size > MAX_FILE_BYTES:
                notes.append(f"{shown} is larger than {MAX_FILE_BYTES >> 20} MB and was not taken")
            else:
                candidates[name] = (path, shown)
    return notes + _copy_imported(problem, files, candidates, kit)


def _copy_imported(problem: int, files: dict, candidates: dict, kit: Path) -> list[str]:
    """Copy the candidate helpers that the graded files import, directly or through one another
    (each read and parsed once), at most MAX_HELPERS of them and MAX_HELPER_BYTES in all."""
    notes, texts, wanted, order = [], {}, [], []
    for (n, _), path in sorted(files.items()):
        if n == problem and path.stat().st_size <= MAX_FILE_BYTES:
            wanted += source.imports(source.read(path), candidates)
    total = 0
    while wanted:
        name = wanted.pop(0)
        if name in texts:
            continue
        path, shown = candidates[name]
        size = path.stat().st_size
        if len(order) >= MAX_HELPERS or total + size > MAX_HELPER_BYTES:
            notes.append(f"{shown} is not taken: a submission's own modules are at most {MAX_HELPERS} files "
                         f"and {MAX_HELPER_BYTES >> 20} MB in all")
            texts[name] = None
            continue
        total += size
        texts[name] = source.read(path)
        order.append(name)
        wanted += source.imports(texts[name], candidates)
    for name in order:
        path, shown = candidates[name]
        _copy_in(path, kit / f"Problem_{problem}" / path.name)
        notes.append(f"{shown} taken with Problem_{problem}'s graded files (a module of your own)")
    unused = sorted(shown for name, (_, shown) in candidates.items() if name not in texts)
    if unused:
        notes.append(f"not taken, as no graded file of Problem {problem} imports them: {', '.join(unused[:10])}"
                     + (f" and {len(unused) - 10} more" if len(unused) > 10 else ""))
    return notes


def _copy_in(path: Path, dst: Path) -> None:
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))  # no link, even now
    with os.fdopen(fd, "rb") as src, open(dst, "wb") as out:
        shutil.copyfileobj(src, out)
