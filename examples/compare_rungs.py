"""Compare model rungs on speed and error: all sphere pairs in 3-D ("full") against the
same model in the plane of symmetry ("planar") and nearest neighbours only ("k2"), for a
20-sphere chain under gravity in a uniform field.

The error is the largest sphere position difference from the full model; magchain's own first-order
estimate of it is in result.model["estimated_error"].
"""

import time

import matplotlib.pyplot as plt
import numpy as np

import magchain as mc

chain = mc.BallChain(
    spheres=20,
    sphere_diameter=1e-3,
    sphere_remanence=1.32,
    sphere_mass=4e-6,
    skin_youngs_modulus=42.7e3,
    skin_thickness=0.1e-3,
)
field = mc.UniformField(strength=0.01, direction=(0.0, 0.0, 1.0))  # T
scene = mc.Scene(chain, steps=[mc.Environment(field=field, gravity=mc.Gravity())])

results, times = {}, {}
for rung in ("full", "planar", "k2"):
    mc.solve(scene, fidelity=rung)  # build and cache the solver first
    t0 = time.perf_counter()
    results[rung] = mc.solve(scene, fidelity=rung)
    times[rung] = time.perf_counter() - t0

reference = results["full"].steps[0].positions
for rung, result in results.items():
    error = np.max(np.linalg.norm(result.steps[0].positions - reference, axis=1))
    print(
        f"{rung:>6}: {1e3 * times[rung]:7.1f} ms, error {1e6 * error:8.2f} um "
        f"(estimated {1e6 * result.model['estimated_error']:.2f} um)"
    )

fig, axes = plt.subplots(1, len(results), figsize=(12, 3.5), constrained_layout=True)
for ax, (rung, result) in zip(axes, results.items(), strict=True):
    result.plot(ax, view="side")  # draw into an Axes of your own figure
    ax.set_title(rung)
fig.savefig("compare_rungs.png", dpi=120)
print("figure: compare_rungs.png")
