"""tests/points.toml: what each handout part is worth, end-to-end points, time limits.

    [parts]        "1.ii" = 19      a part's points, shared by its tests by their marker weights
    [e2e]          "1.ix" = 0       an end-to-end check's points, shared equally by its tests
    [time_limits]  default = 45     worker seconds for all of a part's tests in one run

A part missing from [parts] keeps the points its tests' markers give.
"""
from __future__ import annotations

from pathlib import Path

from grader import layout

POINTS_FILE = layout.TESTS / "points.toml"
DEFAULT_TIME_LIMIT = 45.0


class PointsFileError(ValueError):
    pass


def load(path=POINTS_FILE) -> dict:
    """The file as a dict ({"parts": {...}, "e2e": {...}, "time_limits": {...}}); no file: {}."""
    path = Path(path)
    if not path.is_file():
        return {}
    text = path.read_text(encoding="utf-8")
    try:
        import tomllib  # Python 3.11+
    except ImportError:  # Python 3.10: the file is simple enough to read line by line
        table, current = {}, None
        for raw in text.splitlines():
            line = raw.split("#", 1)[0].strip()
            if line.startswith("[") and line.endswith("]"):
                current = table.setdefault(line[1:-1].strip(), {})
            elif "=" in line and current is not None:
                key, _, value = line.partition("=")
                current[key.strip().strip('"')] = float(value)
        return table
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PointsFileError(f"{path}: not valid TOML ({exc})") from None


def e2e_labels(table: dict | None = None) -> list[str]:
    """Labels of the end-to-end checks."""
    return list((load() if table is None else table).get("e2e", {}))


def test_points(items: list[tuple[str, str, float, bool]], table: dict | None = None) -> dict[str, float]:
    """Points of each test: items are (test id, part, marker points, is_e2e).

    A part with an entry in [parts] shares that many points among its tests in proportion to
    their marker points; an end-to-end check shares its [e2e] points equally; any other part
    keeps the marker points."""
    table = load() if table is None else table
    weights, e2e = table.get("parts", {}), table.get("e2e", {})
    marker_sum, e2e_count = {}, {}
    for _, part, points, is_e2e in items:
        if is_e2e:
            e2e_count[part] = e2e_count.get(part, 0) + 1
        else:
            marker_sum[part] = marker_sum.get(part, 0.0) + points
    out = {}
    for test, part, points, is_e2e in items:
        if is_e2e:
            out[test] = float(e2e.get(part, 0)) / e2e_count[part]
        elif part in weights and marker_sum[part] > 0:
            out[test] = float(weights[part]) * points / marker_sum[part]
        else:
            out[test] = float(points)
    return out


def time_limit(part: str, default: float | None = None, table: dict | None = None) -> float:
    """Seconds of worker time for all of a part's tests in one run ([time_limits], its "default"
    for the other parts; `default` replaces that default)."""
    limits = (load() if table is None else table).get("time_limits", {})
    fallback = float(default if default is not None else limits.get("default", DEFAULT_TIME_LIMIT))
    return float(limits.get(part, fallback))


def check_parts(table: dict | None = None, parts=None) -> None:
    """Raise PointsFileError unless [parts] names exactly the parts the reference's regions carry
    (layout.CODE_PARTS): a part without points, or points for no part, is the instructor's slip."""
    table = load() if table is None else table
    parts = layout.CODE_PARTS if parts is None else parts
    given = set(table.get("parts", {}))
    missing = [p for p in parts if p not in given]
    extra = sorted(given - set(parts), key=layout.part_key)
    if missing or extra:
        raise PointsFileError(
            f"{POINTS_FILE}: [parts] must give points to each graded region's part"
            + (f"; missing: {', '.join(missing)}" if missing else "")
            + (f"; points for no graded region: {', '.join(extra)}" if extra else ""))
