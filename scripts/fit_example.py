"""The worked example of docs/fitting.md: ``magchain fit problems/validation_fit.toml``, its
estimates against the values the synthetic data were made at, and its figure.

    python scripts/fit_example.py                 # runs the fit (about a minute)
    python scripts/fit_example.py --from fit.json # renders a `magchain fit --out` JSON

Writes ``bench/fit_example.md`` and (when it runs the fit) ``figures/fit_validation.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from make_fit_data import TRUTH  # noqa: E402

from magchain.outputs import save_figure, write_text  # noqa: E402

SCALE = {"m": (1e3, "mm"), "T": (1.0, "T")}


def render(data: dict, note: str) -> str:
    rows = [
        "| parameter | scene value | estimate ± std | data made at |",
        "|---|---:|---:|---:|",
    ]
    for key, est in data["parameters"].items():
        f, unit = SCALE.get(est["unit"], (1.0, est["unit"]))
        vals = est["value"] if isinstance(est["value"], list) else [est["value"]]
        stds = est["std"] if isinstance(est["std"], list) else [est["std"]]
        starts = est["start"] if isinstance(est["start"], list) else [est["start"]]
        for i, (v, s, s0, t) in enumerate(zip(vals, stds, starts, TRUTH[key], strict=True)):
            if s == 0.0:
                continue  # held
            name = key if len(vals) == 1 else f"{key}[{'xyz'[i]}]"
            rows.append(
                f"| `{name}` | {f * s0:.4g} {unit} | {f * v:.4g} ± {f * s:.2g} {unit} | "
                f"{f * t:.4g} {unit} |"
            )
    e = data["error"]
    return "\n".join(
        [
            note,
            "",
            *rows,
            "",
            f"Status `{data['status']}` after {data['iterations']} iterations "
            f"({data['evaluations']} sweeps over the eight steps, {data['forward_solves']} "
            f"forward solves, {data['solve_time_s']:.1f} s). Mean sphere error "
            f"{1e3 * e['before']['mean']:.3f} ± {1e3 * e['before']['std']:.3f} mm (max "
            f"{1e3 * e['before']['max']:.3f} mm) at the scene's values, "
            f"{1e3 * e['after']['mean']:.3f} ± {1e3 * e['after']['std']:.3f} mm (max "
            f"{1e3 * e['after']['max']:.3f} mm) at the estimate; residual std "
            f"{1e3 * data['residual_std']:.3f} mm (the data's noise: 0.15 mm); condition "
            f"number {data['identifiability']['condition_number']:.3g}.",
            "",
        ]
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="source", help="a `magchain fit --out` JSON to render")
    ap.add_argument("--out", default=str(ROOT / "bench" / "fit_example.md"))
    args = ap.parse_args(argv)
    load = os.getloadavg()[0]
    if args.source:
        data = json.loads(Path(args.source).read_text())
        note = (
            "From `magchain fit problems/validation_fit.toml --out fit.json` (rendered by "
            "`scripts/fit_example.py --from fit.json`; wall time on 2 shared cores)."
        )
    else:
        from magchain.fitting.estimate import fit
        from magchain.scene_io import load_scene

        t0 = time.perf_counter()
        result = fit(load_scene(ROOT / "problems" / "validation_fit.toml"))
        data = result.json()
        save_figure(result.plot(), ROOT / "figures" / "fit_validation.png")
        note = (
            f"Run by `scripts/fit_example.py` in {time.perf_counter() - t0:.0f} s on 2 shared "
            f"cores (1-minute load average {load:.1f} at the start)."
        )
    text = render(data, note)
    write_text(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
