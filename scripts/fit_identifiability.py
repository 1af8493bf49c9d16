"""What the paper's validation experiment can identify: predicted uncertainties and correlations
of the unknown values, from the implicit-function sensitivities of the eight validation shapes
and a webcam's tracking error.

    python scripts/fit_identifiability.py [--out bench/fit_identifiability.md]

At the scene's values of problems/validation_fit.toml, the Jacobian J of the fit residuals (the
offsets of the sphere centres from the measured centrelines, here the exact ones) with respect to
each candidate parameter is taken once. With the webcam's error (magchain.fitting.synthetic.
WEBCAM: 0.15 mm per coordinate in the image plane) as the residual noise, the covariance of a
least-squares estimate of any subset S is sigma^2 (J_S^T J_S)^-1: its standard deviations and
correlations say what the data can tell apart. A pair whose estimates correlate beyond
magchain.fitting.estimate.CORRELATION_LIMIT is reported confounded, as ``magchain fit`` reports
it. A check against real fits: --draws N fits of noisy synthetic data (default 0).
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from magchain.fitting.estimate import CORRELATION_LIMIT, FitProblem, fit  # noqa: E402
from magchain.fitting.synthetic import WEBCAM, camera_centreline, true_centreline  # noqa: E402
from magchain.outputs import write_text  # noqa: E402
from magchain.scene_io import load_scene, parse_fit  # noqa: E402

CANDIDATES = {
    "robot.skin_thickness": ({"lower": 0.1e-3, "upper": 2.0e-3}, "skin wall", 1e3, "mm"),
    "robot.skin_youngs_modulus": ({"lower": 1e4, "upper": 2e5}, "skin modulus", 1e-3, "kPa"),
    "robot.sphere_remanence": ({"lower": 1.0, "upper": 1.6}, "sphere remanence", 1.0, "T"),
    "magnet.remanence": ({"lower": 1.0, "upper": 1.6}, "magnet remanence", 1.0, "T"),
    "magnet.offset": (
        {"lower": [-0.02, -0.02, -0.02], "upper": [0.02, 0.02, 0.02]},
        "magnet offset",
        1e3,
        "mm",
    ),
}


def label(name: str) -> str:
    base, _, comp = name.partition("[")
    text = CANDIDATES[base][1]
    return f"{text} {'xyz'[int(comp[0])]}" if comp else text


def unit(name: str) -> tuple[float, str]:
    base = name.partition("[")[0]
    return CANDIDATES[base][2], CANDIDATES[base][3]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "bench" / "fit_identifiability.md"))
    ap.add_argument("--draws", type=int, default=0, help="noisy fits to check the prediction")
    args = ap.parse_args(argv)
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    scene = load_scene(ROOT / "problems" / "validation_fit.toml")
    scene = replace(scene, fit=None)
    bounds = parse_fit({"parameters": {k: v[0] for k, v in CANDIDATES.items()}}).parameters
    placeholder = [np.zeros((2, 3))] * len(scene.steps)
    shapes = FitProblem(scene, placeholder, {}).sweep(np.zeros(0)).steps
    lines = [true_centreline(eq.positions, eq.tip) for eq in shapes]
    pr = FitProblem(scene, lines, bounds)
    sw = pr.sweep(pr.map.start)
    jac = pr.jacobian(sw)
    seen = np.linalg.norm(jac, axis=0) > 1e-12 * np.max(np.linalg.norm(jac, axis=0))
    names = list(pr.map.names)
    values = dict(zip(names, pr.map.start, strict=True))
    sigma = WEBCAM["sigma"]

    def cov(idx):
        j = jac[:, idx]
        return sigma**2 * np.linalg.pinv(j.T @ j, rcond=1e-14, hermitian=True)

    def corr(c):
        d = np.sqrt(np.diag(c))
        return c / np.outer(d, d)

    def fmt_std(name, sd):
        f, u = unit(name)
        rel = f" ({100 * sd / abs(values[name]):.2g} %)" if values[name] != 0 else ""
        return f"{f * sd:.3g} {u}{rel}"

    out = [
        f"Computed by `scripts/fit_identifiability.py` in {{elapsed:.0f}} s (1-minute load "
        f"average {load:.1f} at the start).",
        "",
        "The eight validation shapes of problems/validation_fit.toml (psi = 30, 60, 75, 90 deg "
        "down; 90, 75, 60, 30 deg up, the up sequence from the straight chain) at the scene's "
        "values; a side camera in the x-z plane with the webcam error of "
        f"`magchain.fitting.synthetic.WEBCAM` ({1e3 * sigma:.2f} mm per coordinate). "
        "Standard deviations predicted from the implicit-function sensitivities, sigma² "
        "(JᵀJ)⁻¹; `confounded`: the estimates of the pair correlate beyond "
        f"{CORRELATION_LIMIT} (what `magchain fit` reports as such).",
        "",
        "### Each parameter alone (the others known)",
        "",
        "| parameter | scene value | std |",
        "|---|---:|---:|",
    ]
    for k, n in enumerate(names):
        f, u = unit(n)
        sd = fmt_std(n, float(np.sqrt(cov([k])[0, 0]))) if seen[k] else "not seen"
        out.append(f"| {label(n)} | {f * values[n]:.4g} {u} | {sd} |")
    out += [
        "",
        "### Pairs (the two estimated together, the others known)",
        "",
        "| pair | correlation | std of the first | std of the second | verdict |",
        "|---|---:|---:|---:|---|",
    ]
    seen = np.linalg.norm(jac, axis=0) > 1e-12 * np.max(np.linalg.norm(jac, axis=0))
    for a, b in itertools.combinations(np.flatnonzero(seen), 2):
        c = cov([a, b])
        r = float(corr(c)[0, 1])
        verdict = (
            "confounded"
            if abs(r) > CORRELATION_LIMIT
            else ("weakly separated" if abs(r) > 0.95 else "separable")
        )
        if verdict == "confounded":  # the covariance of a singular pair is not a result
            sa = sb = "—"
        else:
            sa, sb = fmt_std(names[a], np.sqrt(c[0, 0])), fmt_std(names[b], np.sqrt(c[1, 1]))
        out.append(
            f"| {label(names[a])} / {label(names[b])} | {r:+.4f} | {sa} | {sb} | {verdict} |"
        )
    blind = [label(n) for n, s in zip(names, seen, strict=True) if not s]
    if blind:
        out += [
            "",
            f"Not seen at all by a side camera: {', '.join(blind)} (it moves the chain out of "
            "the camera's plane, along the line of sight; hold it, or add a second view).",
        ]
    # the set a lab would fit: every seen parameter but the skin modulus (confounded with the
    # wall through E I), and the full seen set
    for title, chosen in (
        (
            "All seen parameters but the skin modulus (known from the material)",
            [k for k, n in enumerate(names) if seen[k] and n != "robot.skin_youngs_modulus"],
        ),
        (
            "The shipped example's set (skin wall, magnet remanence, magnet offset x and z)",
            [
                k
                for k, n in enumerate(names)
                if n
                in (
                    "robot.skin_thickness",
                    "magnet.remanence",
                    "magnet.offset[0]",
                    "magnet.offset[2]",
                )
            ],
        ),
    ):
        c = cov(chosen)
        r = corr(c)
        out += [
            "",
            f"### {title}",
            "",
            "| parameter | std | largest correlation with |",
            "|---|---:|---|",
        ]
        for i, k in enumerate(chosen):
            rr = np.abs(r[i]).copy()
            rr[i] = 0.0
            j = int(np.argmax(rr))
            out.append(
                f"| {label(names[k])} | {fmt_std(names[k], np.sqrt(c[i, i]))} | "
                f"{label(names[chosen[j]])} ({r[i, j]:+.3f}) |"
            )
    if args.draws:
        shipped = {
            "robot.skin_thickness": {"lower": 0.2e-3, "upper": 1.0e-3},
            "magnet.remanence": {"lower": 1.2, "upper": 1.6},
            "magnet.offset": {"lower": [-0.01, 0.0, -0.01], "upper": [0.01, 0.0, 0.01]},
        }
        z, converged = [], 0
        for seed in range(args.draws):
            rng = np.random.default_rng(1000 + seed)
            noisy = [camera_centreline(eq.positions, eq.tip, rng) for eq in shapes]
            res = fit(scene, noisy, shipped)
            if res.status != "converged":
                continue
            converged += 1
            for est in res.parameters:  # the truth is the scene's value, the start
                held = est.std == 0.0
                z.extend(((est.value - est.start) / np.where(held, 1.0, est.std))[~held])
        z = np.asarray(z)
        out += [
            "",
            f"### Check: {args.draws} fits of the shipped set to noisy data made at the scene's "
            "values",
            "",
            f"{converged} of {args.draws} fits converged (seeds 1000 on; each starts at the "
            "truth, so this checks the reported uncertainty, not the basin of convergence). "
            "(estimate − truth) / reported std over all components: RMS "
            f"{np.sqrt(np.mean(z**2)):.2f} (1 when calibrated), largest |z| "
            f"{np.max(np.abs(z)):.2f}, {z.size} values.",
        ]
    text = "\n".join(out).replace("{elapsed:.0f}", f"{time.perf_counter() - t0:.0f}") + "\n"
    write_text(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
