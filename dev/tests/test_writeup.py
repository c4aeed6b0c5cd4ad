"""The written half of the hand-in: the parts table (tools/handin_parts.py), the LaTeX template
(writeup/writeup.tex) and the command that gathers the figures (tools/make_writeup.py).

Every run works on a copy of the kit's writeup/ in tmp_path, with fake plots drawn here; the
repository's own plots/ and writeup/ are never written. No TensorFlow.
"""
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
HANDOUT = REPO.parent / "shared" / "HANDOUT.md"
ALLOWED_PACKAGES = {"geometry", "amsmath", "graphicx", "hyperref"}


def load(name):
    spec = importlib.util.spec_from_file_location(name, REPO / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


tool = load("make_writeup")
parts = tool.handin_parts  # the table the tool reads
FIGURES = [fig for _, fig in parts.figures()]
GRADED = sorted({rel for fig in FIGURES for rel in fig.drawn_by})


# ---- the table --------------------------------------------------------------------------

def test_the_table_lists_the_handouts_written_parts_in_order():
    labels = [p.label for p in parts.PARTS]
    assert labels[:2] == ["Problem 1 (i)", "Problem 1 (iii)"] and labels[-1] == "Problem 3 (vi)"
    assert [p.problem for p in parts.PARTS] == sorted(p.problem for p in parts.PARTS)
    assert len({f.name for f in FIGURES}) == len(FIGURES), "two figures share a file name"
    if not HANDOUT.is_file():
        pytest.skip(f"no handout at {HANDOUT} to compare the numbering with")
    text = HANDOUT.read_text(encoding="utf-8")
    sections = re.split(r"^#+ \**Problem (\d)", text, flags=re.M)
    numbered = {int(sections[i]): re.findall(r"^(?:- )?\(([ivx]+)\) ", sections[i + 1], re.M)
                for i in range(1, len(sections), 2)}
    for problem in (1, 2, 3):
        handout = iter(numbered[problem])  # the table's parts, in order, among the handout's
        table = [p.part for p in parts.PARTS if p.problem == problem]
        assert all(any(n == h for h in handout) for n in table), (problem, table, numbered[problem])


def test_each_figure_is_made_by_a_real_command():
    submission = load("make_submission")
    assert set(GRADED) <= set(submission.GRADED)
    svm_names = re.findall(r'PLOTS_DIR / f"([^"]+)"', (REPO / "Problem_1" / "svm_tf.py").read_text())
    assert svm_names, "svm_tf.py's plot names not found"
    for fig in FIGURES:
        assert fig.drawn_by and all((REPO / rel).is_file() for rel in fig.drawn_by), fig.name
        folder = REPO / fig.folder
        words = fig.command.split()
        if words[0] != "python":  # tensorboard, jupyter: screenshots taken by hand
            assert fig.plot is None and fig.how, fig.name
            continue
        script = folder / words[1]
        assert script.is_file(), f"{fig.name}: {fig.folder}/{words[1]} does not exist"
        own = script.read_text(encoding="utf-8")  # its options: in it or in a sibling it imports
        texts = [own] + [p.read_text(encoding="utf-8") for p in folder.glob("*.py")
                         if re.search(rf"^\s*(from|import) {p.stem}\b", own, re.M)]
        for option in re.findall(r"--\w+", fig.command):
            assert any(f'"{option}"' in t for t in texts), f"{fig.name}: {words[1]} has no {option}"
        assert fig.plot.startswith("plots/")
        if words[1] == "svm_tf.py":  # its plot names are f-strings of --type and --feature
            opts = dict(re.findall(r"--(\w+) (\w+)", fig.command))
            made = {n.replace("{args.type}", opts["type"]).replace(
                "{args.feature}", opts.get("feature", "identity")) for n in svm_names}
            assert Path(fig.plot).name in made, (fig.name, made)
        else:
            assert f'"../{fig.plot}"' in own or f"'../{fig.plot}'" in own, \
                f"{words[1]} does not write {fig.plot}"


# ---- the template -----------------------------------------------------------------------

def strip_comments(tex: str) -> str:
    return "\n".join(re.sub(r"(?<!\\)%.*", "", line) for line in tex.splitlines())


def braced(tex: str, start: int) -> tuple[str, int]:
    """The {...} group starting at tex[start] (nested braces allowed) and the index after it."""
    assert tex[start] == "{", tex[start:start + 40]
    depth = 0
    for i in range(start, len(tex)):
        depth += {"{": 1, "}": -1}.get(tex[i], 0) if tex[i - 1] != "\\" else 0
        if depth == 0:
            return tex[start + 1:i], i + 1
    raise AssertionError("unbalanced braces")


def template_sections():
    """[(problem, numeral, question, [figure files])] of writeup.tex, in its order."""
    tex = strip_comments((REPO / "writeup" / "writeup.tex").read_text(encoding="utf-8"))
    body = tex[tex.index(r"\begin{document}"):]
    sections = []
    for m in re.finditer(r"\\handinpart(?=\{)", body):
        problem, i = braced(body, m.end())
        numeral, i = braced(body, i)
        question, _ = braced(body, i)
        sections.append([problem, numeral, question, []])
    starts = [m.start() for m in re.finditer(r"\\handinpart(?=\{)", body)] + [len(body)]
    for k, section in enumerate(sections):
        chunk = body[starts[k]:starts[k + 1]]
        section[3] = re.findall(r"\\handinfigure(?:\[[^\]]*\])?\{([^}]*)\}", chunk)
    return [tuple(s) for s in sections], tex, body


def test_the_template_has_every_written_part_in_order():
    sections, _, _ = template_sections()
    expected = [(str(p.problem), p.part, parts.latex(p.question)) for p in parts.PARTS]
    assert [s[:3] for s in sections] == expected


def test_the_template_includes_each_parts_figures_and_no_other():
    sections, tex, body = template_sections()
    assert [s[3] for s in sections] == [[f.name for f in p.figures] for p in parts.PARTS]
    # \includegraphics only inside the macro that checks the file first
    assert body.count(r"\includegraphics") == 0 and tex.count(r"\includegraphics") == 1
    assert re.search(r"\\IfFileExists\{figures/#2\}\s*\{\\includegraphics\[width=#1\]\{figures/#2\}\}", tex)
    packages = {name.strip() for group in re.findall(r"\\usepackage(?:\[[^\]]*\])?\{([^}]*)\}", tex)
                for name in group.split(",")}
    assert packages <= ALLOWED_PACKAGES, packages - ALLOWED_PACKAGES


# ---- the command ------------------------------------------------------------------------

@pytest.fixture
def kit(tmp_path):
    """A kit with the template, the graded files (an hour old) and no plots yet."""
    root = tmp_path / "kit"
    shutil.copytree(REPO / "writeup", root / "writeup", ignore=shutil.ignore_patterns("figures", "*.pdf"))
    old = time.time() - 3600
    for rel in GRADED:
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("# graded file\n")
        os.utime(path, (old, old))
    return root


def draw_png(path: Path, title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(2, 1.5))
    ax.plot([0, 1], [0, 1])
    ax.set_title(title)
    fig.savefig(path, dpi=50)
    plt.close(fig)


def run_tool(kit, *args, capsys):
    tool.main(["--kit", str(kit), *args])
    return capsys.readouterr().out


def lines_by_figure(out: str) -> dict:
    found = {}
    for line in out.splitlines():
        m = re.match(r"(present|missing|stale|untrained) +figures/(\S+)", line)
        if m:
            found[m.group(2)] = (m.group(1), line)
    return found


def make_every_figure(kit, capsys) -> dict:
    """Every plot as the scripts would write it, the detect.py ones each taken after its run,
    the screenshots saved by hand; returns {figure: the bytes it should hold}."""
    shared, made = parts.shared_plots(), {}
    for fig in FIGURES:
        if fig.plot and fig.plot not in shared:
            draw_png(kit / fig.plot, fig.name)
            made[fig.name] = (kit / fig.plot).read_bytes()
    for fig in FIGURES:
        if fig.plot in shared:
            draw_png(kit / fig.plot, fig.name)  # this run's plot, overwriting the last one
            assert f"took {fig.plot}" in run_tool(kit, "--take", fig.name, capsys=capsys)
            made[fig.name] = (kit / fig.plot).read_bytes()
        elif fig.plot is None:
            draw_png(kit / "writeup" / "figures" / fig.name, fig.name)
            made[fig.name] = (kit / "writeup" / "figures" / fig.name).read_bytes()
    return made


def test_no_plots_every_figure_missing_with_its_command(kit, capsys):
    report = lines_by_figure(run_tool(kit, capsys=capsys))  # returns: exit status 0
    assert set(report) == {f.name for f in FIGURES}
    for fig in FIGURES:
        state, line = report[fig.name]
        assert state == "missing" and fig.run in line, line
        if fig.plot in parts.shared_plots():
            assert f"--take {fig.name}" in line, line
    assert not list((kit / "writeup").glob("figures/*"))


def test_every_plot_made_every_figure_present(kit, capsys):
    made = make_every_figure(kit, capsys)
    report = lines_by_figure(run_tool(kit, capsys=capsys))
    assert {name: state for name, (state, _) in report.items()} == {f.name: "present" for f in FIGURES}
    for fig in FIGURES:  # each figure holds its own run's plot, the taken ones included
        assert (kit / "writeup" / "figures" / fig.name).read_bytes() == made[fig.name], fig.name
    assert len(set(made.values())) == len(FIGURES)


def test_a_graded_file_changed_after_its_plot_makes_it_stale(kit, capsys):
    make_every_figure(kit, capsys)
    later = time.time() + 60
    os.utime(kit / "Problem_3" / "A2C.py", (later, later))
    report = lines_by_figure(run_tool(kit, capsys=capsys))
    state, line = report["p3_reward_history.png"]
    assert state == "stale" and "Problem_3/A2C.py" in line and "cd Problem_3 && python A2C.py" in line
    assert [n for n, (s, _) in report.items() if s != "present"] == ["p3_reward_history.png"]
    # run again: the new plot replaces the copy
    draw_png(kit / "plots" / "p3_reward_history.png", "again")
    os.utime(kit / "plots" / "p3_reward_history.png", (later + 1, later + 1))
    assert lines_by_figure(run_tool(kit, capsys=capsys))["p3_reward_history.png"][0] == "present"


def test_a_plot_drawn_on_an_untrained_backbone_says_so(kit, capsys):
    make_every_figure(kit, capsys)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(2, 1.5))  # what detect.py writes for a --weights none model
    fig.savefig(kit / "plots" / "detect_conv.png", dpi=50,
                metadata={"Warning": "UNTRAINED BACKBONE (retrain.py --weights none): ..."})
    plt.close(fig)
    report = lines_by_figure(run_tool(kit, capsys=capsys))
    state, line = report["p2_xi_detect_conv.png"]
    assert state == "untrained" and "python retrain.py" in line and "--scheme conv" in line, line
    assert [n for n, (s, _) in report.items() if s != "present"] == ["p2_xi_detect_conv.png"]


def pdf_pages(path: Path) -> int:
    return len(re.findall(rb"/Type\s*/Page(?![a-zA-Z])", path.read_bytes()))


def test_pdf_has_one_page_per_written_part(kit, capsys):
    draw_png(kit / "plots" / "svm_linear.png", "linear")
    run_tool(kit, "--pdf", capsys=capsys)
    assert pdf_pages(kit / "writeup" / "figures.pdf") == len(parts.PARTS)


def test_zip_holds_the_template_and_figures_for_overleaf(kit, capsys):
    draw_png(kit / "plots" / "svm_linear.png", "linear")
    (kit / "writeup" / "writeup.aux").write_text("compiled\n")
    out = run_tool(kit, "--zip", capsys=capsys)
    assert "writeup.zip" in out
    with zipfile.ZipFile(kit / "writeup.zip") as zf:
        assert sorted(zf.namelist()) == ["figures/svm_linear.png", "writeup.tex"]


@pytest.mark.parametrize("name, says", [("nope.png", "no such figure"),
                                        ("p3_reward_history.png", "does not exist yet"),
                                        ("p1_ix_hog_pedestrian.png", "by hand")])
def test_take_refuses_what_it_cannot_take(kit, capsys, name, says):
    with pytest.raises(SystemExit) as exit_:
        tool.main(["--kit", str(kit), "--take", name])
    assert exit_.value.code == 2 and says in capsys.readouterr().err


def test_the_command_line_exits_0_with_figures_missing(kit):
    proc = subprocess.run([sys.executable, str(REPO / "tools" / "make_writeup.py"), "--kit", str(kit)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("\nmissing ") + proc.stdout.startswith("missing ") == len(FIGURES)
    help_ = subprocess.run([sys.executable, str(REPO / "tools" / "make_writeup.py"), "--help"],
                           capture_output=True, text=True, timeout=60)
    assert help_.returncode == 0 and "--take" in help_.stdout and "--zip" in help_.stdout


# ---- compiling the template -------------------------------------------------------------

@pytest.mark.parametrize("with_figures", [True, False], ids=["figures", "none-yet"])
def test_the_template_compiles(kit, capsys, with_figures):
    latexmk, pdflatex = shutil.which("latexmk"), shutil.which("pdflatex")
    if not (latexmk or pdflatex):
        pytest.skip("neither latexmk nor pdflatex is on PATH: the template is not compiled here")
    if with_figures:
        make_every_figure(kit, capsys)
    cmd = ([latexmk, "-pdf", "-interaction=nonstopmode", "-halt-on-error", "writeup.tex"] if latexmk
           else [pdflatex, "-interaction=nonstopmode", "-halt-on-error", "writeup.tex"])
    proc = subprocess.run(cmd, cwd=kit / "writeup", capture_output=True, text=True, timeout=120)
    pdf = kit / "writeup" / "writeup.pdf"
    assert proc.returncode == 0 and pdf.is_file(), proc.stdout[-3000:]
    log = (kit / "writeup" / "writeup.log").read_text(errors="replace")
    included = set(re.findall(r"<figures/([^,>\s]+)", log))  # pdflatex logs each included image
    assert included == ({f.name for f in FIGURES} if with_figures else set())
    # pdflatex compresses its page objects: its log counts them
    assert re.search(r"Output written on writeup\.pdf \((\d+) pages?", log), log[-2000:]
