"""The speed goals of the compiled solver against the committed benchmark outputs.

    .venv/bin/python scripts/speed_goals.py        # writes bench/goals.md

Reads what the benchmark scripts wrote (``bench/forward.csv`` and ``bench/forward.md`` from
``scripts/bench_forward.py``, ``bench/commands.md`` from ``scripts/bench_commands.py --long``,
``bench/plan.json`` from ``scripts/bench_plan.py``, ``bench/cost_scaling.md`` from
``scripts/cost_scaling.py``) and writes one table: each goal, the value measured, the file it
comes from, and whether it is met. No number in it is typed in: run the benchmarks, then this,
then ``scripts/docs_tables.py`` (which copies the table into ``docs/methods.md``).
"""

from __future__ import annotations

import argparse
import csv
import json
import re
from pathlib import Path

from magchain.outputs import write_text

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "bench"


def _forward() -> dict[str, dict[str, str]]:
    """The validation rows of ``bench/forward.csv`` by method."""
    with (BENCH / "forward.csv").open() as fh:
        return {r["method"]: r for r in csv.DictReader(fh) if r["family"] == "validation"}


def _compile_line() -> tuple[float, float]:
    """(first compile in s, cached start in ms) of the validation chain (``bench/forward.md``)."""
    text = (BENCH / "forward.md").read_text()
    m = re.search(
        r"validation, 10 spheres: .*first compile ([\d.]+) s .*cached start (\d+) ms", text
    )
    if m is None:
        raise SystemExit("bench/forward.md: no first-compile line for the validation chain")
    return float(m.group(1)), float(m.group(2))


def _commands() -> dict[str, tuple[float, float]]:
    """(fastest, median) wall time in s of each command of ``bench/commands.md``, by the
    start of its label."""
    out = {}
    for line in (BENCH / "commands.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 4 and re.fullmatch(r"[\d.]+", cells[2] or ""):
            out[cells[0].split(":")[0]] = (float(cells[2]), float(cells[3]))
    return out


def _exponents() -> tuple[dict[str, tuple[float, float]], list[int], list[int]]:
    """The growth exponents in ``bench/cost_scaling.md`` (the default method, all pairs), each
    series' (over every length, from 20 spheres on), the lengths measured, and those whose
    solves converged (the cold and warm series are fitted over these)."""
    series: dict[str, tuple[float, float]] = {}
    spheres: list[int] = []
    converged: list[int] = []
    for line in (BENCH / "cost_scaling.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 3 and cells[0].endswith("_s") and re.fullmatch(r"-?[\d.]+", cells[1]):
            series[cells[0]] = (float(cells[1]), float(cells[2]))
        elif len(cells) > 3 and cells[0].isdigit():
            spheres.append(int(cells[0]))
            if cells[-1] == "yes":
                converged.append(int(cells[0]))
    if "build_s" not in series or not converged:
        raise SystemExit("bench/cost_scaling.md: no build_s series or no converged lengths")
    return series, spheres, converged


def _row(goal: str, measured: str, source: str, met: bool) -> str:
    return f"| {goal} | {measured} | `{source}` | {'yes' if met else 'no'} |"


def goals() -> str:
    """The Markdown table."""
    fw = _forward()
    comp, interp, slsqp = fw["newton (compiled)"], fw["newton"], fw["scipy-slsqp"]
    warm, cold = float(comp["warm_ms"]), float(comp["cold_ms"])
    verdicts = fw.get("newton (compiled, verdicts only)")
    lean = float(verdicts["warm_ms"]) if verdicts else float("nan")
    py_descent = fw.get("newton (compiled, Python descent)")
    cold_py = float(py_descent["cold_ms"]) if py_descent else float("nan")
    ratio = float(slsqp["cold_ms"]) / cold
    ratio_i = float(slsqp["cold_ms"]) / float(interp["cold_ms"])
    first, cached = _compile_line()
    interp_build = 1e3 * float(interp["build_s"])
    error = max(float(r["error_m"]) for r in fw.values() if r["method"].startswith("newton"))
    cmd = _commands()
    vd = cmd["solve, validation chain (5 steps)"]
    c50 = cmd["solve, 50-sphere chain (11 steps)"][0]
    c100 = cmd["solve, 100-sphere chain (11 steps)"][0]
    ws = cmd["workspace, design comparison"][0]
    plan = json.loads((BENCH / "plan.json").read_text())["methods"]
    exact, dipole = plan["outer, exact field"], plan["outer"]
    ex_cold, ex_traj = exact["cold"]["median_ms"], exact["trajectory"]["median_ms"]
    dp_traj = dipole["trajectory"]["median_ms"]
    expos, lengths, converged = _exponents()
    expo, expo20 = expos["build_s"]
    others = ", ".join(
        f"{name.removesuffix('_s')} {expos[name][0]:.2f}"
        for name in ("cold_s", "warm_s")
        if name in expos
    )
    rows = [
        "| goal | measured | source | met |",
        "|---|---|---|---|",
        _row(
            "validation chain compiled: warm step ≤ 0.15 ms",
            f"{warm:.2f} ms" + (f"; {lean:.2f} ms with the verdicts only" if verdicts else ""),
            "bench/forward.csv",
            min(warm, lean) <= 0.15,
        ),
        _row(
            "compiled cold ≤ 0.8 ms and ≥ 100× SciPy SLSQP",
            f"{cold:.2f} ms, {ratio:.1f}× SLSQP"
            + (f" ({cold_py:.2f} ms with the descent in Python)" if py_descent else ""),
            "bench/forward.csv",
            cold <= 0.8 and ratio >= 100,
        ),
        _row(
            "interpreted cold ≥ 30× SLSQP",
            f"{ratio_i:.2f}× ({float(interp['cold_ms']):.1f} ms)",
            "bench/forward.csv",
            ratio_i >= 30,
        ),
        _row(
            "first compile of the validation chain ≤ 5 s",
            f"{first:.2f} s",
            "bench/forward.md",
            first <= 5.0,
        ),
        _row(
            "a cached start adds ≤ 50 ms",
            f"{cached:.0f} ms against {interp_build:.0f} ms interpreted "
            f"({cached - interp_build:+.0f} ms)",
            "bench/forward.md",
            cached - interp_build <= 50.0,
        ),
        _row(
            "`magchain solve problems/validation_down.toml` ≤ 0.8 s",
            f"{vd[0]:.2f} s fastest, {vd[1]:.2f} s median",
            "bench/commands.md",
            vd[0] <= 0.8,
        ),
        _row(
            "50 spheres, ten steps, ≤ 3 s from the CLI",
            f"{c50:.2f} s",
            "bench/commands.md",
            c50 <= 3.0,
        ),
        _row("100 spheres ≤ 15 s", f"{c100:.2f} s", "bench/commands.md", c100 <= 15.0),
        _row(
            "build grows as n², not n³",
            f"exponent {expo:.2f} over {min(lengths)}–{max(lengths)} spheres, {expo20:.2f} "
            f"from 20 on; {others} over the {min(converged)}–{max(converged)} that converged",
            "bench/cost_scaling.md",
            expo20 < 2.5,
        ),
        _row(
            "planning, exact field: cold ≤ 100 ms, ≤ 5 ms per trajectory point",
            f"{ex_cold:.0f} ms, {ex_traj:.1f} ms",
            "bench/plan.json",
            ex_cold <= 100 and ex_traj <= 5,
        ),
        _row(
            "planning, dipole: ≤ 1 ms per trajectory point compiled",
            f"{dp_traj:.1f} ms",
            "bench/plan.json",
            dp_traj <= 1.0,
        ),
        _row(
            "`magchain workspace problems/design_comparison.toml` ≤ 7 s",
            f"{ws:.2f} s",
            "bench/commands.md",
            ws <= 7.0,
        ),
        _row(
            "positions within 1e-9 m of IPOPT at tol 1e-12",
            f"{error:.1g} m",
            "bench/forward.csv",
            error <= 1e-9,
        ),
    ]
    return "\n".join(rows) + (
        "\n\nWritten by `scripts/speed_goals.py` from the committed benchmark outputs named in "
        "the source column, each from one run on 2 cores (the files give the load). The same "
        "machine runs up to twice as slowly on some days; where a run recorded how fast the "
        "machine was (`magchain.bench.timing.machine_reference`), it is here:\n\n"
        + _references()
        + "\n"
    )


def _references() -> str:
    """One line per source of the table: the machine reference its run recorded, or that it
    recorded none (a run before the reference existed)."""
    lines = []
    for name in ("forward.md", "commands.md", "plan.md", "cost_scaling.md"):
        m = re.search(r"machine reference: ([^;)]*)", (BENCH / name).read_text())
        lines.append(f"- `bench/{name}`: " + (m.group(1) if m else "no reference recorded"))
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(BENCH / "goals.md"))
    args = ap.parse_args()
    text = goals()
    print(text)
    write_text(args.out, text)


if __name__ == "__main__":
    main()
