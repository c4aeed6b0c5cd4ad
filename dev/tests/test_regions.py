"""Regions found the way real submissions keep them: without their hint comments, saved with a
byte-order mark or CRLF, with a syntax error in another part, with a marker gone (grader/regions.py,
grader/source.py)."""
import codecs

import numpy as np
import pytest

from dev import gate
from grader import kit, layout, regions, run, source
from grader.sandbox import client

GRADED = [layout.rel_path(p, n) for p in layout.GRADED for n in layout.GRADED[p]]


def ref(rel):
    return (layout.REPO_ROOT / rel).read_text(encoding="utf-8")


# ---- reading a file as Python does --------------------------------------------------------------

def test_a_bom_crlf_and_an_encoding_cookie_read_as_python_reads_them():
    text = ref("Problem_1/svm_tf.py")
    assert source.decode(codecs.BOM_UTF8 + text.encode()) == text
    assert source.decode(text.replace("\n", "\r\n").encode()) == text
    latin = "# -*- coding: latin-1 -*-\nNAME = 'Jos\xe9'\n"
    decoded = source.decode(latin.encode("latin-1"))
    assert "Jos\xe9" in decoded and decoded.startswith("# -*- coding: utf-8 -*-\n")
    namespace = {}
    exec(compile(decoded.encode("utf-8"), "<latin>", "exec"), namespace)  # as the worker imports it
    assert namespace["NAME"] == "Jos\xe9"


def test_sibling_imports_are_found_in_a_file_with_a_bom():
    data = codecs.BOM_UTF8 + b"import numpy\nfrom HOG import hog_descriptor\nimport utils\n"
    assert source.imports(source.decode(data), {"HOG", "utils", "svm_tf"}) == ["HOG", "utils"]


# ---- regions by position ------------------------------------------------------------------------

@pytest.mark.parametrize("rel", GRADED)
def test_every_region_is_found_without_its_comments(rel):
    text = ref(rel)
    stripped = gate.strip_region_comments(text, rel)
    assert stripped != text
    found, problems = regions.locate(stripped)
    assert not problems and all(r.label is None for r in found)
    pairs, why = regions.match(regions.find_regions(text, rel), found)
    assert not why and len(pairs) == len(found)


@pytest.mark.parametrize("rel", GRADED)
def test_a_part_spliced_into_a_file_without_comments_takes_the_reference_elsewhere(rel):
    text = ref(rel)
    ref_regions = regions.find_regions(text, rel)
    stripped = gate.strip_region_comments(text, rel)
    for part in sorted({layout.part_of_label(r.label) for r in ref_regions}):
        spliced, origin, notes = regions.splice(stripped, text, part, rel)
        assert not notes
        others = {r.label for r in ref_regions} - {layout.part_label(part)}
        assert {o for o in origin if isinstance(o, str)} == others
        compile(spliced, rel, "exec")


def test_a_label_that_contradicts_the_position_is_not_trusted():
    rel = "Problem_1/svm_tf.py"
    text = ref(rel).replace("# Problem 1 (vi):", "# Problem 1 (ii):", 1)
    spliced, origin, notes = regions.splice(text, ref(rel), "1.ii", rel)
    assert any("labelled Problem 1 (ii)" in n and "Problem 1 (vi)" in n for n in notes), notes


def test_a_syntax_error_in_another_part_is_replaced_by_the_reference():
    rel = "Problem_1/svm_tf.py"
    files = {rel: ref(rel)}
    broken = gate.apply_regions(files, {f"{rel}:circle_phi": "return (  # unclosed"})[rel]
    broken = gate.strip_region_comments(broken, rel)
    with pytest.raises(SyntaxError):
        compile(broken, rel, "exec")
    spliced, origin, notes = regions.splice(broken, ref(rel), "1.ii", rel)
    assert not notes
    compile(spliced, rel, "exec")


# ---- graded the same: a BOM, CRLF and no comments -----------------------------------------------

@pytest.fixture
def kit_root(tmp_path):
    if client.MODE == "inprocess":
        pytest.skip("this machine runs the probes in the test process (KIT_SANDBOX=inprocess)")
    old = run.KIT_ROOT
    (tmp_path / "Problem_1").mkdir()

    def use(data: bytes):
        client.stop_all()
        (tmp_path / "Problem_1" / "svm_tf.py").write_bytes(data)
        run.set_kit_root(tmp_path)
    yield use
    client.stop_all()
    run.set_kit_root(old)


def test_a_bom_crlf_file_without_comments_is_graded_like_the_plain_file(kit_root):
    from problem_1 import probes_p1
    rel = "Problem_1/svm_tf.py"
    files = {rel: ref(rel)}
    # A mistake in 1.ii: the worker of 1.vi must still see the reference's 1.ii, and the
    # submission's own basis functions.
    text = gate.apply_regions(files, {f"{rel}:SVM.call": "y_est = tf.matmul(x, self.W) + self.b"})[rel]
    W, b = np.ones((2, 1), np.float32), np.array([1.0], np.float32)
    x = np.eye(2, dtype=np.float32)
    points = np.array([[0.5, -0.5], [1.0, 2.0]], np.float32)
    seen = []
    for data in (text.encode(), codecs.BOM_UTF8 + gate.strip_region_comments(text, rel).replace("\n", "\r\n").encode()):
        kit_root(data)
        seen.append((kit.worker("1.ii").call(probes_p1.call_output, W, b, x),
                     kit.worker("1.vi").call(probes_p1.call_output, W, b, x),
                     kit.worker("1.vi").call(probes_p1.basis_features, "circle_phi", points)))
        assert not run.NOTES
    (ii, vi, phi), (ii_bom, vi_bom, phi_bom) = seen
    np.testing.assert_allclose(ii_bom, ii)
    np.testing.assert_allclose(vi_bom, vi)
    np.testing.assert_allclose(np.asarray(phi_bom[0]), np.asarray(phi[0]))
    np.testing.assert_allclose(ii_bom, x @ W + b)   # the submission's mistake, in its own part
    np.testing.assert_allclose(vi_bom, x @ W - b)   # the reference's SVM.call in 1.vi's worker


# ---- line breaks Python does not count: a comment pasted from a PDF ---------------------------

ODD_BREAKS = "\u2028\x0c\x85\x0b\x1c\u2029"   # str.splitlines() breaks at each; Python does not


def with_pdf_comments(text: str) -> str:
    """`text` with a comment holding odd line breaks above the file's first region, inside every
    region (after its start marker) and at the end."""
    out = []
    for line in source.lines(text):
        out.append(line)
        if line.strip() == regions.START:
            out.append(f"{line[:len(line) - len(line.lstrip())]}# pasted: x{ODD_BREAKS}y")
    first = next(k for k, ln in enumerate(out) if ln.strip() == regions.START)
    out.insert(first, f"{out[first][:len(out[first]) - len(out[first].lstrip())]}# from the handout:{ODD_BREAKS}Eq. (1)")
    return "\n".join(out) + f"\n# end{ODD_BREAKS}\n"


def test_source_lines_split_at_newlines_only():
    assert source.lines("a\u2028b\x0cc\nd\n") == ["a\u2028b\x0cc", "d"]
    assert source.lines("a\nb") == ["a", "b"] and source.lines("") == [] and source.lines("\n") == [""]
    assert source.decode("a\r\nb\rc\x85\u2028\n".encode()) == "a\nb\nc\x85\u2028\n"  # CR, CRLF: as Python


@pytest.mark.parametrize("rel", GRADED)
def test_odd_line_breaks_in_comments_keep_every_splice_compiling(rel):
    text = ref(rel)
    odd = with_pdf_comments(text)
    compile(odd, rel, "exec")   # the file as handed in: Python runs it
    ref_regions = regions.find_regions(text, rel)
    found, problems = regions.locate(odd)
    assert not problems and len(found) == len(ref_regions)
    lines, odd_lines = source.lines(text), source.lines(odd)
    for r, s in zip(ref_regions, found):
        body = [ln for ln in odd_lines[s.start + 1:s.end] if "pasted:" not in ln]
        assert body == lines[r.start + 1:r.end] and s.where == r.where and s.label == r.label
    for part in sorted({layout.part_of_label(r.label) for r in ref_regions}):
        spliced, origin, notes = regions.splice(odd, text, part, rel)
        assert not notes
        compile(spliced, rel, "exec")
        assert len(origin) == len(source.lines(spliced))
        for k, o in enumerate(origin):   # the submission's own lines keep their line numbers
            if isinstance(o, int):
                assert source.lines(spliced)[k] == odd_lines[o - 1]


def test_a_file_with_odd_line_breaks_in_comments_gets_full_marks(tmp_path):
    if client.MODE == "inprocess":
        pytest.skip("this machine runs the probes in the test process (KIT_SANDBOX=inprocess)")
    import json
    import subprocess
    import sys
    rel = "Problem_1/svm_tf.py"
    (tmp_path / "Problem_1").mkdir()
    (tmp_path / rel).write_text(with_pdf_comments(ref(rel)), encoding="utf-8")
    out = tmp_path / "r.json"
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/problem_1/test_svm.py",
         "tests/problem_1/test_svm_grading.py", "-k", "custom_features or basis_function_makes_data_separable",
         f"--kit-root={tmp_path}", f"--results-json={out}"],
        cwd=layout.REPO_ROOT, capture_output=True, text=True, timeout=600)
    tests = [t for t in json.loads(out.read_text()).values() if t["part"] == "1.vi"]
    assert len(tests) >= 4, proc.stdout[-3000:]
    assert all(t["outcome"] == "passed" for t in tests), [t["message"] for t in tests if t["outcome"] != "passed"]


# ---- a part's code that needs the submission's own other region --------------------------------

R2 = "Problem_2/retrain.py"


def own_names(ii: str, iii: str, comments: bool = True) -> str:
    text = gate.apply_regions({R2: ref(R2)}, {R2 + ":retrain@2.ii": ii, R2 + ":retrain@2.iii": iii})[R2]
    return text if comments else gate.strip_region_comments(text, R2)


II_OWN = '''
bottleneck_x, bottleneck_y = next(iter(bottleneck_train_ds))
retrain_input = keras.Input(shape=bottleneck_x.shape)
retrain_layer = keras.layers.Dense(bottleneck_y.shape[-1], name="classifier")
activation_layer = keras.layers.Softmax()
retrain_model = keras.Model(retrain_input, activation_layer(retrain_layer(retrain_input)))
loss = keras.losses.CategoricalCrossentropy()
metric = keras.metrics.CategoricalAccuracy()
'''


def bound_names(text: str) -> set:
    import ast
    return {n.id for n in ast.walk(ast.parse(text)) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}


@pytest.mark.parametrize("comments", [True, False])
def test_a_name_only_the_submissions_other_region_binds_keeps_that_region(comments):
    sub = own_names(II_OWN, "model = keras.Sequential([base_model, retrain_layer, activation_layer])\n",
                    comments)
    spliced, origin, notes = regions.splice(sub, ref(R2), "2.iii", R2)
    assert "activation_layer" in bound_names(spliced)
    assert "Problem 2 (ii)" not in origin  # no line of the reference's 2.ii
    assert len(notes) == 1 and "activation_layer" in notes[0] and "Problem 2 (ii)" in notes[0], notes
    compile(spliced, R2, "exec")


def test_names_the_reference_binds_too_keep_the_reference():
    """2.iii reads only names the handout's 2.ii binds: a mistake in the student's 2.ii stays out."""
    sub = own_names(II_OWN.replace("Softmax()", "ReLU()") + "extra = 1\n",
                    "model = keras.Sequential([base_model, retrain_model])\n")
    spliced, origin, notes = regions.splice(sub, ref(R2), "2.iii", R2)
    assert not notes and "ReLU" not in spliced and "Problem 2 (ii)" in origin


def test_a_name_bound_outside_the_regions_needs_no_region():
    sub = own_names(II_OWN, "model = keras.Sequential([base_model, retrain_layer, activation_layer])\n")
    sub = sub.replace("BATCH_SIZE = 100\n", "BATCH_SIZE = 100\nactivation_layer = None\n")
    spliced, origin, notes = regions.splice(sub, ref(R2), "2.iii", R2)
    assert not notes and "Problem 2 (ii)" in origin


def test_a_name_bound_in_another_function_does_not_keep_its_region():
    """`phi2`, bound in 1.vi's circle_phi, cannot reach 1.ii's code: the reference stays there."""
    rel = "Problem_1/svm_tf.py"
    sub = gate.apply_regions({rel: ref(rel)}, {rel + ":circle_phi": "phi2 = 1\nphi = x\n"})[rel]
    r = next(r for r in regions.find_regions(sub, rel) if r.label == "Problem 1 (ii)")
    lines = source.lines(sub)
    lines.insert(r.start + 1, r.indent + "unused = phi2")
    sub = "\n".join(lines) + "\n"
    spliced, origin, notes = regions.splice(sub, ref(rel), "1.ii", rel)
    assert not notes and "phi2 = 1" not in spliced
