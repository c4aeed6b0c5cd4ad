"""Gather the figures of your write-up (the PDF half of the hand-in) and say what is left to do.

    python tools/make_writeup.py                 # copy the plots into writeup/figures/, report
    python tools/make_writeup.py --take p2_xiii_saliency_correct.png   # keep the plot just made
    python tools/make_writeup.py --zip           # writeup.zip, to upload to Overleaf
    python tools/make_writeup.py --pdf           # writeup/figures.pdf: each part and its plots

It prints one line per figure: present, missing (with the command that makes it), stale
(older than the graded file whose code drew it: run the command again) or untrained (drawn
with an untrained backbone: retrain with the ImageNet weights, then run it again). Write your answers
in writeup/writeup.tex and compile it in writeup/ (latexmk -pdf writeup.tex), or upload the
zip to Overleaf (New Project, Upload Project). The parts and their figures are listed in
tools/handin_parts.py.
"""
import argparse
import re
import shutil
import sys
import textwrap
import zipfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # handin_parts.py lies beside this file
import handin_parts  # noqa: E402

KIT = Path(__file__).resolve().parents[1]
TEMPLATE = "writeup.tex"
# What compiling writeup.tex leaves in writeup/, and the PDFs: kept out of the zip.
LATEX_OUTPUTS = {".aux", ".log", ".out", ".toc", ".fls", ".fdb_latexmk", ".synctex.gz", ".pdf"}


def copy_plots(kit: Path, figures_dir: Path) -> None:
    """Copy each kit plot that only one command writes, when it is newer than its copy.
    copy2 keeps the plot's time, which the stale check compares with the graded files'."""
    shared = handin_parts.shared_plots()
    for _, fig in handin_parts.figures():
        if fig.plot is None or fig.plot in shared:
            continue
        src, dst = kit / fig.plot, figures_dir / fig.name
        if src.is_file() and (not dst.is_file() or src.stat().st_mtime > dst.stat().st_mtime):
            figures_dir.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst)


def how_to_make(fig) -> str:
    """The command that makes a figure, and what else to do to get it into writeup/figures/."""
    if fig.plot is None:
        return f"by hand: {fig.run}; {fig.how}; save it as writeup/figures/{fig.name}"
    steps = fig.run + (f" ({fig.how})" if fig.how else "")
    if fig.plot in handin_parts.shared_plots():  # other commands overwrite the same plot
        steps += f", then python tools/make_writeup.py --take {fig.name}"
    return steps


def png_warning(path: Path) -> str:
    """The "Warning" text a script wrote into a PNG (detect.py: an untrained backbone), or ""."""
    try:
        from PIL import Image  # Pillow: installed with matplotlib

        with Image.open(path) as image:
            return str(getattr(image, "text", {}).get("Warning", ""))
    except Exception:  # not a PNG, or unreadable: nothing said
        return ""


def status(kit: Path, figures_dir: Path, fig) -> tuple[str, str]:
    """("present" | "missing" | "stale" | "untrained", what to do)."""
    path = figures_dir / fig.name
    if not path.is_file():
        return "missing", how_to_make(fig)
    newer = [rel for rel in fig.drawn_by
             if (kit / rel).is_file() and (kit / rel).stat().st_mtime > path.stat().st_mtime]
    if newer:
        return "stale", f"older than {', '.join(newer)}; again: {how_to_make(fig)}"
    if "UNTRAINED" in png_warning(path):
        return "untrained", ("drawn with an untrained backbone (retrain.py --weights none or a "
                             "stand-in); retrain with the ImageNet weights (python retrain.py), "
                             f"then again: {how_to_make(fig)}")
    return "present", ""


def report(kit: Path, figures_dir: Path) -> list[str]:
    lines, counts = [], {"present": 0, "missing": 0, "stale": 0, "untrained": 0}
    width = max(len(fig.name) for _, fig in handin_parts.figures()) + len("figures/")
    for part, fig in handin_parts.figures():
        state, todo = status(kit, figures_dir, fig)
        counts[state] += 1
        where = part.label + (" (optional)" if fig.optional else "")
        line = f"{state:9} {'figures/' + fig.name:{width}}  {where}"
        lines.append(line + (f": {todo}" if todo else ""))
    lines.append(", ".join(f"{n} {state}" for state, n in counts.items() if n or state != "untrained")
                 + ". The commands run "
                 "from the kit's folder; an optional figure backs an answer up (the handout does "
                 "not ask for it).")
    return lines


def write_zip(writeup: Path, out: Path) -> int:
    """The writeup folder for an online LaTeX service: writeup.tex and figures/ at the zip's top."""
    def latex_output(p):
        return p.parent == writeup and any(p.name.endswith(s) for s in LATEX_OUTPUTS)

    files = [p for p in sorted(writeup.rglob("*")) if p.is_file() and p.resolve() != out.resolve()
             and not p.name.startswith(".") and not latex_output(p)]
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        for p in files:
            zf.write(p, p.relative_to(writeup).as_posix())
    return len(files)


def wrap(text: str, width: int) -> str:
    """Break a question into lines of about width characters, never inside $math$ (mathtext
    needs both $ on one line); math counts by what it shows, not by its markup."""
    chunks = text.split("$")
    for i in range(1, len(chunks), 2):  # the math: its spaces hold the word together
        chunks[i] = chunks[i].replace(" ", "\0")
    lines, line = [], ""
    for word in "$".join(chunks).split():
        if line and shown_len(line) + 1 + shown_len(word) > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}" if line else word
    return "\n".join(lines + [line]).replace("\0", " ")


def shown_len(text: str) -> int:
    return len(re.sub(r"[${}_^\0]", "", re.sub(r"\\[a-zA-Z]+", "x", text)))


def write_pdf(kit: Path, figures_dir: Path, out: Path) -> int:
    """One page per written part: its number, its short question and its figures (or notes)."""
    import matplotlib

    matplotlib.use("Agg")  # files only, no window
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    out.parent.mkdir(parents=True, exist_ok=True)
    with PdfPages(out) as pdf:
        for part in handin_parts.PARTS:
            fig = plt.figure(figsize=(8.5, 11))
            fig.text(0.08, 0.95, part.label, fontsize=18, weight="bold", va="top")
            fig.text(0.08, 0.91, wrap(handin_parts.plain(part.question), 85), fontsize=11, va="top",
                     linespacing=1.5)
            if not part.figures:
                fig.text(0.08, 0.75, "(a written answer: no figure)", fontsize=11, style="italic")
            n = len(part.figures)
            top, bottom, gap = 0.78, 0.05, 0.04
            height = (top - bottom - gap * (n - 1)) / max(n, 1)
            for k, figure in enumerate(part.figures):
                ax = fig.add_axes([0.08, top - (k + 1) * height - k * gap, 0.84, height])
                ax.axis("off")
                state, todo = status(kit, figures_dir, figure)
                ax.set_title(f"figures/{figure.name}" + ("" if state == "present" else f" ({state})"),
                             fontsize=9)
                image, note = None, f"missing: figures/{figure.name}"
                if state != "missing":
                    try:
                        image = mpimg.imread(figures_dir / figure.name)
                    except Exception as exc:  # a broken file: say so on its page
                        note, todo = f"cannot read figures/{figure.name}", str(exc)
                if image is not None:
                    ax.imshow(image)
                else:
                    ax.text(0.5, 0.5, "\n".join([note] + textwrap.wrap(todo, 80)),
                            ha="center", va="center", fontsize=9, family="monospace",
                            bbox={"boxstyle": "round", "facecolor": "white", "edgecolor": "red"})
            pdf.savefig(fig)
            plt.close(fig)
    return len(handin_parts.PARTS)


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="python tools/make_writeup.py",
        description="Copy the plots of the written parts into writeup/figures/ and report, per "
                    "figure, present, missing (with the command that makes it) or stale (older "
                    "than the graded file whose code drew it). Exits 0 even when figures are "
                    "missing: it is a report.",
        epilog="Then write your answers in writeup/writeup.tex and compile it in writeup/ "
               "(latexmk -pdf writeup.tex, or pdflatex twice), or upload the --zip file to "
               "Overleaf (New Project, Upload Project).")
    parser.add_argument("--take", action="append", default=[], metavar="FIGURE",
                        help="copy the kit's plot of FIGURE into writeup/figures/ now, e.g. "
                             "p2_xiii_saliency_correct.png right after its detect.py run: "
                             "saliency.png is overwritten by each run, so each is kept "
                             "this way (may be repeated)")
    parser.add_argument("--zip", nargs="?", const="", metavar="FILE",
                        help="also zip the writeup folder for Overleaf (default FILE: "
                             "writeup.zip in the kit's folder)")
    parser.add_argument("--pdf", nargs="?", const="", metavar="FILE",
                        help="also write a PDF of every written part with its question and "
                             "figures, for a write-up made without LaTeX (default FILE: "
                             "writeup/figures.pdf)")
    parser.add_argument("--kit", type=Path, default=KIT, metavar="DIR",
                        help="the kit's folder, with plots/ and writeup/ (default: the folder above tools/)")
    args = parser.parse_args(argv)

    kit = args.kit.resolve()
    writeup = kit / "writeup"
    figures_dir = writeup / "figures"
    by_name = {fig.name: fig for _, fig in handin_parts.figures()}
    for name in args.take:
        fig = by_name.get(name) or by_name.get(f"{name}.png")
        if fig is None:
            parser.error(f"--take {name}: no such figure; the figures are: {', '.join(by_name)}")
        if fig.plot is None:
            parser.error(f"--take {name}: you add this one by hand ({fig.how}), "
                         f"as writeup/figures/{fig.name}")
        if not (kit / fig.plot).is_file():
            parser.error(f"--take {name}: {fig.plot} does not exist yet; make it with: {fig.run}")
        figures_dir.mkdir(parents=True, exist_ok=True)
        shutil.copy2(kit / fig.plot, figures_dir / fig.name)
        print(f"took {fig.plot} as writeup/figures/{fig.name}")
    if args.zip is not None and not (writeup / TEMPLATE).is_file():
        parser.error(f"--zip: writeup/{TEMPLATE} is missing from {kit}")

    copy_plots(kit, figures_dir)
    print("\n".join(report(kit, figures_dir)))
    print("Next: your answers in writeup/writeup.tex, then cd writeup && latexmk -pdf writeup.tex "
          "(or --zip for Overleaf, --pdf for the figures without LaTeX).")
    if args.zip is not None:
        out = Path(args.zip) if args.zip else kit / "writeup.zip"
        n = write_zip(writeup, out)
        print(f"Wrote {out} ({n} files): on Overleaf, New Project, Upload Project, then Recompile.")
    if args.pdf is not None:
        out = Path(args.pdf) if args.pdf else figures_dir.parent / "figures.pdf"
        n = write_pdf(kit, figures_dir, out)
        print(f"Wrote {out} ({n} pages, one per written part).")


if __name__ == "__main__":
    main()
