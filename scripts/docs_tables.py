"""Copy the committed benchmark tables into the documentation pages.

Every measured number in ``README.md`` and ``docs/*.md`` sits between two marker comments::

    <!-- table:bench/forward.md -->
    ...generated, do not edit...
    <!-- end -->

and is generated from the committed output it names: a Markdown file written by a benchmark
script is copied as it is; a JSON file is rendered by the function registered for it in
:data:`RENDERERS` (``path#view`` chooses one of several views of one file). Run it after a
benchmark::

    python scripts/docs_tables.py            # rewrite the pages
    python scripts/docs_tables.py --check    # exit 1 and name the pages that are out of date

The test suite runs the check, so documentation cannot fall behind the committed benchmarks.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
MARKER = re.compile(
    r"(?P<open><!-- table:(?P<source>[^ #>]+)(?:#(?P<view>[\w-]+))? -->\n)"
    r"(?P<body>.*?)"
    r"(?P<close><!-- end -->)",
    re.DOTALL,
)
"""A generated block: the opening marker, the generated text, the closing marker."""


def pages(root: Path = ROOT) -> list[Path]:
    """The pages that may hold generated blocks: README.md and docs/**/*.md."""
    found = [root / "README.md", *sorted((root / "docs").rglob("*.md"))]
    return [p for p in found if p.is_file() and not p.is_symlink()]


def _row(*cells: str) -> str:
    """One Markdown table row."""
    return "| " + " | ".join(cells) + " |"


def _fmt(x: float, digits: int = 4) -> str:
    """``x`` to ``digits`` significant digits, without a trailing exponent for ordinary sizes."""
    return f"{x:.{digits}g}"


def _workspace_results(data: dict[str, Any]) -> str:
    """The design comparison's table from ``bench/workspace.json``."""
    designs = data["designs"]
    names = list(designs)
    rows = [
        ("reach at full length (mm)", lambda d: _fmt(d["reach_mm"])),
        ("workspace area (mm²)", lambda d: f"{d['area_mm2']:.1f}"),
        (
            f"of the revolute-joint bound πL²/2 = {data['revolute_bound_mm2']:.1f} mm²",
            lambda d: f"{100 * d['area_fraction']:.1f} %",
        ),
        ("volume of revolution (mm³)", lambda d: f"{d['volume_mm3']:.0f}"),
        (
            "smallest turning radius along C (mm), at length (mm)",
            lambda d: (
                f"{d['min_turning_radius_mm']:.3f}, at {_fmt(d['min_turning_radius_length_mm'])}"
            ),
        ),
        (
            "smallest turning radius at full length, along B (mm)",
            lambda d: f"{d['full_length_turning_radius_mm']:.3f}",
        ),
        ("U-turn radius at full length (mm)", lambda d: f"{d['u_turn_radius_mm']:.3f}"),
        ("model rung", lambda d: f"`{d['model']}`"),
        (
            "converged, stable, snaps",
            lambda d: f"{_yes(d['converged'])}, {_yes(d['stable'])}, {d['snaps']}",
        ),
        ("solves", lambda d: str(d["solves"])),
    ]
    out = [_row("", *(designs[n].get("label", n) for n in names)), "|---|" + "---:|" * len(names)]
    out += [_row(label, *(f(designs[n]) for n in names)) for label, f in rows]
    t = data.get("tip_magnet_rod_with_table_moment")
    if t:
        out += [
            "",
            "With the tip magnet's moment as Table I prints it "
            f"({1e3 * t['magnet_moment']:.3g} mA m²) instead of the remanence's: area "
            f"{t['area_mm2']:.1f} mm², volume {t['volume_mm3']:.0f} mm³, "
            f"U-turn radius {t['u_turn_radius_mm']:.3f} mm.",
        ]
    return "\n".join(out)


def _yes(flag: bool) -> str:
    return "yes" if flag else "**no**"


def _tip_error(data: dict[str, Any]) -> str:
    """Largest tip error of the rod models against their references, by segment count."""
    series = data["tip_error_m"]
    cols = list(series)
    counts = sorted({int(k[1:]) for s in series.values() for k in s})
    out = ["| N | " + " | ".join(cols) + " |", "|---:|" + "---:|" * len(cols)]
    for n in counts:
        cells = []
        for c in cols:
            v = next((e for k, e in series[c].items() if int(k[1:]) == n), None)
            cells.append("—" if v is None else _length(v))
        out.append(f"| {n} | " + " | ".join(cells) + " |")
    orders = []
    for c in cols:
        vals = [series[c][k] for k in sorted(series[c], key=lambda k: int(k[1:]))]
        orders.append(f"{math.log2(vals[-2] / vals[-1]):.2f}" if len(vals) > 1 else "—")
    out.append("| observed order, last doubling | " + " | ".join(orders) + " |")
    return "\n".join(out)


def _length(v: float) -> str:
    """A length in m, written in µm or mm."""
    return f"{v * 1e6:.3g} µm" if v < 1e-5 else f"{v * 1e3:.3g} mm"


def _rod_areas(data: dict[str, Any]) -> str:
    """The rods' workspace areas against their references' polygons, by segment count N."""
    ref = data["rod_area_vs_reference"]
    by_n: dict[str, dict[int, tuple[str, float]]] = {}
    for design, r in ref.items():
        for key, area in r.items():
            if key != "reference_mm2":
                rung = key.removesuffix("_mm2")
                by_n.setdefault(design, {})[int(rung[1:])] = (rung, area - r["reference_mm2"])
    counts = sorted({n for d in by_n.values() for n in d})
    out = [
        _row("", "reference (mm²)", *(f"N = {n}" for n in counts)),
        "|---|---:|" + "---:|" * len(counts),
    ]
    for design, r in ref.items():
        rungs = by_n.get(design, {})
        kind = "".join(sorted({rung[0] for rung, _ in rungs.values()}))
        cells = (f"{rungs[n][1]:+.4f}" if n in rungs else "—" for n in counts)
        out.append(_row(f"{design} ({kind}N), mm²", f"{r['reference_mm2']:.3f}", *cells))
    return "\n".join(out)


def _angle_step(data: dict[str, Any]) -> str:
    """Workspace areas as the field-angle step of B halves, with the extrapolation."""
    by_step = data["area_mm2_by_b_step"]
    steps = sorted(by_step, key=float, reverse=True)
    designs = list(by_step[steps[0]])
    out = ["| B step | " + " | ".join(designs) + " |", "|---:|" + "---:|" * len(designs)]
    for s in steps:
        out.append(_row(f"{_fmt(float(s))}°", *(f"{by_step[s][d]:.3f}" for d in designs)))
    ext = data["area_mm2_extrapolated"]
    out.append(_row("Richardson extrapolation", *(f"{ext[d]:.3f}" for d in designs)))
    if "2.5" in by_step:
        err = {d: ext[d] - by_step["2.5"][d] for d in designs}
        cells = (f"{err[d]:.3f} ({100 * err[d] / ext[d]:.3f} %)" for d in designs)
        out.append(_row("error of the default 2.5° step", *cells))
    return "\n".join(out)


def _timing(data: dict[str, Any]) -> str:
    """One sentence: the command's wall time from ``bench/workspace.timing.json``."""
    runs = data["runs"]
    loads = [r["load_average_1min_before"] for r in runs if "load_average_1min_before" in r]
    load = ""
    if loads:
        load = f", 1-minute load average {min(loads):.1f}–{max(loads):.1f} before the runs"
    return (
        f"`{data['command']}`: {data['median_s']:.1f} s wall time, median of {len(runs)} runs on "
        f"{data['cpus']} cores{load}."
    )


def _rung_errors(rows: list[dict[str, str]]) -> str:
    """Each rung's error on the validation chain at ψ = 30° (IPOPT rows of results.csv)."""
    sel = [r for r in rows if r["scene"] == "validation-psi30" and r["method"] == "ipopt"]
    out = ["| rung | error (m) | estimate (m) |", "|---|---:|---:|"]
    for r in sorted(sel, key=lambda r: float(r["error_m"])):
        est = r.get("estimated_error", "")
        est = f"{float(est):.2g}" if est not in ("", "nan") else "—"
        out.append(f"| `{r['model']}` | {float(r['error_m']):.2g} | {est} |")
    return "\n".join(out)


RENDERERS: dict[str, Callable[[Any], str]] = {
    "bench/workspace.json": _workspace_results,
    "bench/workspace.convergence.json#tip-error": _tip_error,
    "bench/workspace.convergence.json#rod-areas": _rod_areas,
    "bench/workspace.convergence.json#angle-step": _angle_step,
    "bench/workspace.timing.json": _timing,
    "bench/results.csv#rung-errors": _rung_errors,
}
"""``source[#view]`` of a JSON or CSV output -> the function that renders it as Markdown (a JSON
file is given parsed, a CSV file as a list of rows, each a dict by column name)."""


def render(source: str, view: str | None, root: Path = ROOT) -> str:
    """The generated text for one block (without a trailing newline)."""
    path = root / source
    if not path.is_file():
        raise FileNotFoundError(f"{source}: named by a table marker, but not committed")
    if path.suffix == ".md" and view is None:
        return path.read_text(encoding="utf-8").strip("\n")
    key = source if view is None else f"{source}#{view}"
    if key not in RENDERERS:
        raise KeyError(f"{key}: no renderer (known: {', '.join(sorted(RENDERERS))})")
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".csv":
        return RENDERERS[key](list(csv.DictReader(io.StringIO(text))))
    return RENDERERS[key](json.loads(text))


def update(text: str, root: Path = ROOT) -> str:
    """``text`` with every generated block regenerated."""

    def repl(m: re.Match[str]) -> str:
        body = render(m.group("source"), m.group("view"), root)
        return f"{m.group('open')}{body}\n{m.group('close')}"

    return MARKER.sub(repl, text)


def stale_pages(root: Path = ROOT) -> list[Path]:
    """The pages whose generated blocks differ from what the committed outputs give."""
    out = []
    for page in pages(root):
        text = page.read_text(encoding="utf-8")
        if update(text, root) != text:
            out.append(page)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only report pages that are out of date")
    args = ap.parse_args(argv)
    try:
        stale = stale_pages()
    except (FileNotFoundError, KeyError) as err:
        print(f"docs_tables: {err}", file=sys.stderr)
        return 2
    if args.check:
        for page in stale:
            print(f"docs_tables: {page.relative_to(ROOT)} is out of date", file=sys.stderr)
        return 1 if stale else 0
    for page in stale:
        tmp = page.with_name(page.name + ".tmp")
        tmp.write_text(update(page.read_text(encoding="utf-8")), encoding="utf-8")
        tmp.replace(page)
        print(f"docs_tables: updated {page.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
