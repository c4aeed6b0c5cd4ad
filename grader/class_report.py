"""A class's outputs (grades.csv, scores.png, report.md) from its submissions' results, and the
shards of a class graded on several machines: which shard a submission is in, the record a
shard leaves in its folder, and the merge of the shards into one class's outputs.

A submission's shard is a hash of its folder or zip name, not its place in the list: adding a
submission to the class never moves another to a different shard. The outputs depend only on
the submissions (in the order grade-all finds them) and their results, so the merge of the
shards writes the same files as one run over the whole class.
"""
from __future__ import annotations

import csv
import hashlib
import json
import os
import shutil
import statistics
from collections import Counter, defaultdict
from pathlib import Path

from grader import layout, source
from grader.results import write_json

SHARD_SCHEMA = "cs237b-shard/1"


class MergeError(Exception):
    """The shard folders do not make up one whole class."""


# --------------------------------------------------------------------------- shards
def shard_of(sub: dict, n: int) -> int:
    """The shard (1..n) of a submission: a hash of its folder or zip name."""
    name = Path(sub["path"]).name.encode("utf-8", "surrogateescape")
    return int.from_bytes(hashlib.sha256(name).digest()[:8], "big") % n + 1


def shard_name(k: int, n: int) -> str:
    return f"shard-{k}-of-{n}"


def write_shard_record(out: Path, k: int, n: int, subs: list[dict], digest: str, finished: bool) -> None:
    """DIR/shard-K-of-N.json: the whole class's submissions (in order), the shard's, the test
    list's digest, and whether the shard has graded all of its submissions."""
    write_json(out / f"{shard_name(k, n)}.json", {
        "schema": SHARD_SCHEMA, "shard": [k, n], "finished": finished, "manifest_digest": digest,
        "submissions": subs, "graded": [s["id"] for s in subs if shard_of(s, n) == k]})


def merge(dirs: list[Path], out: Path) -> dict:
    """Merge the folders of a class's shards into `out`: results/, manifest.json and the class's
    outputs, as one run over the whole class writes them; returns write_outputs' summary with the
    submissions' results. Raises MergeError."""
    shards: dict[int, tuple[Path, dict]] = {}
    for d in map(Path, dirs):
        files = sorted(d.glob("shard-*-of-*.json"))
        if not files:
            raise MergeError(f"{d} holds no shard-K-of-N.json: it is not the --out-dir of a "
                             "grade-all --shard run")
        for f in files:
            try:
                record = json.loads(f.read_text(encoding="utf-8"))
                k, n = record["shard"]
            except (OSError, ValueError, KeyError, TypeError) as exc:
                raise MergeError(f"{f} cannot be read ({exc})") from None
            if record.get("schema") != SHARD_SCHEMA:
                raise MergeError(f"{f} is not a grade-all shard record")
            if k in shards and shards[k][0].resolve() != d.resolve():
                raise MergeError(f"shard {k}/{n} is in both {shards[k][0]} and {d}")
            shards[k] = (d, record)
    sizes = sorted({rec["shard"][1] for _, rec in shards.values()})
    if len(sizes) > 1:
        raise MergeError(f"the folders hold shards of different splits (N = {', '.join(map(str, sizes))})")
    n = sizes[0]
    missing = [f"{k}/{n}" for k in range(1, n + 1) if k not in shards]
    if missing:
        raise MergeError(f"shard {', '.join(missing)} missing: grade it (--shard K/N) or name its folder")
    first = shards[1][1]
    ids = [s["id"] for s in first["submissions"]]
    for k, (d, rec) in sorted(shards.items()):
        if not rec.get("finished"):
            raise MergeError(f"shard {k}/{n} (in {d}) has not finished: run its grade-all --shard {k}/{n} "
                             "command again (it resumes)")
        if [s["id"] for s in rec["submissions"]] != ids:
            raise MergeError(f"shard {k}/{n} (in {d}) graded another class than shard 1/{n} "
                             f"(in {shards[1][0]}): grade every shard from the same SUBMISSIONS")
        if rec.get("manifest_digest") != first.get("manifest_digest"):
            raise MergeError(f"shard {k}/{n} (in {d}) graded another test list than shard 1/{n}: "
                             "grade every shard with the same kit and options")
    results = {}
    (out / "results").mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o700)  # grades and submissions' results: for the grader only
    for k, (d, rec) in sorted(shards.items()):
        for sid in rec["graded"]:
            src, dst = d / "results" / f"{sid}.json", out / "results" / f"{sid}.json"
            try:
                results[sid] = json.loads(src.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise MergeError(f"the results of {sid} (shard {k}/{n}) cannot be read ({exc}): run "
                                 f"its grade-all --shard {k}/{n} command again") from None
            if not dst.exists() or not os.path.samefile(src, dst):
                shutil.copyfile(src, dst)
    unplaced = sorted(set(ids) - set(results))
    if unplaced:
        raise MergeError(f"no shard graded {', '.join(unplaced[:5])}")
    manifest = shards[1][0] / f"manifest-{shard_name(1, n)}.json"
    if manifest.is_file():
        shutil.copyfile(manifest, out / "manifest.json")
    return dict(write_outputs(first["submissions"], results, out), results=results)


# --------------------------------------------------------------------------- outputs
def write_outputs(subs: list[dict], results: dict, out: Path) -> dict:
    """grades.csv, scores.png and report.md from the results of every submission (taken in the
    order of `subs`, so the files do not depend on the order they were graded in)."""
    results = {s["id"]: results[s["id"]] for s in subs if s["id"] in results}
    parts, checks = {}, {}
    for r in results.values():
        for label, row in r.get("parts", {}).items():
            parts[label] = max(parts.get(label, 0.0), row["max_score"])
        for label, row in r.get("e2e", {}).items():
            checks[label] = max(checks.get(label, 0.0), row["max_score"])
    part_labels = sorted(parts, key=layout.part_key)
    check_labels = sorted(checks, key=layout.part_key)
    with open(out / "grades.csv", "w", newline="", encoding="utf-8") as f:
        w = _SafeWriter(f)
        w.writerow(["submission", "names", "sids", "emails", *part_labels,
                    *[f"{c} (end-to-end)" for c in check_labels], "total", "max_score", "status"])
        for s in subs:
            r = results.get(s["id"], {})
            status = ("setup error: " + r["setup_error"][:200]) if r.get("setup_error") else \
                "; ".join(r.get("notes", [])[:3]) or "graded"
            w.writerow([s["id"], s["names"], s["sids"], s["emails"],
                        *[f"{r.get('parts', {}).get(p, {}).get('score', 0.0):g}" for p in part_labels],
                        *[_check_cell(r.get("e2e", {}).get(c)) for c in check_labels],
                        f"{r.get('score', 0.0):g}", f"{r.get('max_score', 0.0):g}", status])
    _plot(results, parts, part_labels, out / "scores.png")
    (out / "report.md").write_text(_report(subs, results, parts, part_labels), encoding="utf-8")
    return {"parts": part_labels, "submissions": len(results)}


class _SafeWriter:
    """csv.writer whose cells are text to a spreadsheet: a student's name or note starting with
    `=` is not a formula, and no control character reaches the file."""

    def __init__(self, f):
        self._w = csv.writer(f)

    def writerow(self, row):
        self._w.writerow([source.spreadsheet_cell(c) for c in row])


def _check_cell(row) -> str:
    """An end-to-end check's cell: passed or failed (its points too, where it carries any)."""
    if not row:
        return "not run"
    verdict = "passed" if row["tests"] and row["passed"] == row["tests"] else "failed"
    return f"{verdict} ({row['score']:g})" if row.get("max_score") else verdict


def _md(text) -> str:
    """Student text in a Markdown table cell: printable, one line, no cell breaks."""
    return source.printable(str(text), keep="").replace("|", "\\|")


def _plot(results: dict, parts: dict, part_labels: list[str], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    labels = part_labels + ["total"]
    cols = min(4, len(labels))
    rows = -(-len(labels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.4 * rows), squeeze=False)
    for ax, label in zip(axes.flat, labels):
        if label == "total":
            values, top = [r.get("score", 0.0) for r in results.values()], max(
                [r.get("max_score", 0.0) for r in results.values()] or [1.0])
        else:
            values = [r.get("parts", {}).get(label, {}).get("score", 0.0) for r in results.values()]
            top = parts[label]
        ax.hist(values, bins=min(10, max(1, int(top) + 1)), range=(0, max(top, 1e-9)), color="tab:blue")
        ax.set_title(f"{label} (of {top:g})", fontsize=9)
        ax.set_xlim(0, max(top, 1e-9))
    for ax in list(axes.flat)[len(labels):]:
        ax.axis("off")
    fig.suptitle(f"Scores per part, {len(results)} submissions", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _report(subs: list[dict], results: dict, parts: dict, part_labels: list[str]) -> str:
    failing = Counter()
    messages = defaultdict(Counter)
    part_of = {}
    for r in results.values():
        for t in r.get("tests", []):
            if t["outcome"] != "passed":
                failing[t["name"]] += 1
                messages[t["name"]][t.get("summary") or "(no message)"] += 1
                part_of[t["name"]] = t["part"] + (" (end-to-end)" if t["e2e"] else "")
    totals = [r.get("score", 0.0) for r in results.values()]
    maximum = max([r.get("max_score", 0.0) for r in results.values()] or [0.0])
    lines = [f"# Grading report: {len(results)} submissions", ""]
    if totals:
        lines += [f"Total: mean {statistics.mean(totals):.1f}, median {statistics.median(totals):g}, "
                  f"max {max(totals):g}, min {min(totals):g} (of {maximum:g}).", ""]
    warnings = sorted({w for r in results.values() for w in r.get("warnings", [])})
    lines += [f"**Warning:** {_md(w)}" for w in warnings] + ([""] if warnings else [])
    errors = [s["id"] for s in subs if results.get(s["id"], {}).get("setup_error")]
    if errors:
        lines += [f"**Not graded (grader setup errors):** {_md(', '.join(errors))}", ""]
    lines += ["| part | mean | full marks | of |", "| --- | ---: | ---: | ---: |"]
    for p in part_labels:
        scores = [r.get("parts", {}).get(p, {}).get("score", 0.0) for r in results.values()]
        full = sum(abs(x - parts[p]) < 1e-9 for x in scores)
        lines.append(f"| {p} | {statistics.mean(scores):.2f} | {full}/{len(scores)} | {parts[p]:g} |")
    lines += ["", "## Most common failing tests", "",
              "| failed by | part | test | most common message |", "| ---: | --- | --- | --- |"]
    for name, n in failing.most_common(15):
        text, _ = messages[name].most_common(1)[0]
        text = _md(text.replace("\n", " "))[:200]
        lines.append(f"| {n}/{len(results)} | {part_of[name]} | `{name.split('::', 1)[-1]}` | {text} |")
    return "\n".join(lines) + "\n"
