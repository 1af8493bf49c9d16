"""The exact cylinder field: magchain's closed form against magpylib's, in time and in value.

    .venv/bin/python scripts/bench_field.py        # about 20 s

On the validation magnet (76.2 × 38.1 mm, N52) and the validation chain's ten sphere centres at
ψ = 30° (``problems/validation_down.toml`` on the gimbal path of
:func:`magchain.bench.loads.validation_path`):

- one sample of the field and its gradient
  (:func:`~magchain.physics.cylinder.cylinder_field_and_gradient`: 70 observers, seven per
  sphere for the central differences), what the exact-field solver evaluates several times per
  step, with each backend (``backend="magchain"``, its unit-cylinder field compiled and in
  NumPy, or ``"magpylib"``), ``--calls`` times per round, fastest of ``--rounds`` rounds, the
  variants alternating in one process;
- the import of magpylib in a fresh interpreter after NumPy and ``scipy.linalg`` (what a command
  on a magnet scene paid for it before), fastest of ``--imports`` runs;
- the largest difference between the two backends' fields, relative to the field's magnitude, at
  20 000 random observers around the magnet (inside it, on its axis and on the cylinder through
  its rim included).

Writes ``bench/field.md`` (``--out``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from magchain.bench.loads import validation_path
from magchain.bench.timing import per_call
from magchain.models.factory import build_model
from magchain.outputs import write_text
from magchain.physics import cylinder
from magchain.physics.cylinder import cylinder_field, cylinder_field_and_gradient
from magchain.physics.dipole import cylinder_remanence
from magchain.scene_io import load_scene
from magchain.solve.methods import make_method

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "problems" / "validation_down.toml"
BACKENDS = ("magchain", "magpylib")


def _none() -> None:
    return None


def _import_ms(runs: int) -> float:
    code = (
        "import time, numpy, scipy.linalg\n"
        "t = time.perf_counter()\nimport magpylib\n"
        "print(time.perf_counter() - t)"
    )
    times = [
        float(
            subprocess.run(
                [sys.executable, "-c", code], capture_output=True, text=True, check=True
            ).stdout
        )
        for _ in range(runs)
    ]
    return 1e3 * min(times)


def _largest_difference(diameter: float, length: float, br: float, n: int) -> float:
    rng = np.random.default_rng(7)
    a, h = 0.5 * diameter, 0.5 * length
    rho = np.abs(rng.normal(size=n)) * 3.0 * a
    z = rng.normal(size=n) * 3.0 * h
    rho[: n // 20] = 0.0  # on the axis
    rho[n // 20 : n // 10] = a  # on the cylinder through the rim (off the rim itself)
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    pts = np.column_stack([rho * np.cos(phi), rho * np.sin(phi), z])
    pts = pts[np.abs(np.abs(z) - h) > 1e-9 * a]
    b = [cylinder_field(pts, diameter, length, br, (0, 0, 0), (0, 0, 1), k) for k in BACKENDS]
    return float(np.max(np.linalg.norm(b[0] - b[1], axis=1) / np.linalg.norm(b[1], axis=1)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=300)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--imports", type=int, default=5)
    ap.add_argument("--out", default=str(ROOT / "bench" / "field.md"))
    args = ap.parse_args()

    path = validation_path(SCENE)
    magnet = load_scene(SCENE).steps[1].magnet  # ψ = 30°
    pts = make_method("newton", build_model(path.robot)).solve(path.params(30.0)).positions
    d, length = magnet.diameter, magnet.length
    br = cylinder_remanence(d, length, float(magnet.moment))
    centre = np.asarray(magnet.position, dtype=float)
    axis = np.asarray(magnet.direction, dtype=float)
    native = cylinder.native_field

    def with_native(k: str, on: bool):
        def sample() -> object:
            cylinder.native_field = native if on else _none
            try:
                return cylinder_field_and_gradient(pts, d, length, br, centre, axis, k)
            finally:
                cylinder.native_field = native

        return sample

    variants = {
        "compiled": with_native("magchain", True),
        "magchain": with_native("magchain", False),
        "magpylib": with_native("magpylib", False),
    }
    compiled = native() is not None
    if not compiled:
        del variants["compiled"]
    for fn in variants.values():  # magpylib is imported at its first call: not timed
        fn()
    sample = per_call(variants, args.calls, args.rounds)
    if compiled:  # the compiled closed form is NumPy's to the last bit
        got, want = variants["compiled"](), variants["magchain"]()
        assert all(np.array_equal(a, b) for a, b in zip(got, want, strict=True))
    imp = _import_ms(args.imports)
    diff = _largest_difference(d, length, br, 20_000)
    load = os.getloadavg()[0]
    comp = f"{sample['compiled']:.1f}" if compiled else "— (no compiler)"
    lines = [
        "| what | magchain, compiled | magchain, NumPy | magpylib |",
        "|---|---:|---:|---:|",
        f"| field and gradient at the 10 spheres (70 observers), µs per sample "
        f"| {comp} | {sample['magchain']:.1f} | {sample['magpylib']:.1f} |",
        f"| import, ms (after NumPy and `scipy.linalg`) | — | — | {imp:.0f} |",
        "",
        f"Largest difference of the two fields, relative to |B|, at 20 000 observers around the "
        f"magnet (inside, on the axis, on the cylinder through the rim): {diff:.1e}.",
        "",
        f"Measured by `scripts/bench_field.py` on {os.cpu_count()} cores (1-minute load average "
        f"{load:.1f} at the end): the validation magnet ({1e3 * d:.1f} × {1e3 * length:.1f} mm) "
        "and the validation chain at ψ = 30°; fastest of "
        f"{args.rounds} rounds of {args.calls} samples, the variants alternating (*compiled*: "
        "the field from the observers' axial coordinates on in C, `magchain/physics/axial.c`, its "
        "values NumPy's "
        f"to the last bit, checked); the import fastest of {args.imports} fresh interpreters.",
        "",
    ]
    text = "\n".join(lines)
    write_text(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
