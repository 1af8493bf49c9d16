"""Fit a scene to measured shapes: estimate the skin's Young's modulus of a chain.

The "measured" centrelines are synthetic: the shapes of a chain whose skin is stiffer than the
scene says (60 kPa instead of 42.7 kPa), traced with a webcam's tracking error. The fit starts
from the scene's value and finds the stiffer skin.
"""

from dataclasses import replace

import numpy as np

import magchain as mc
from magchain.fitting.synthetic import camera_centreline

chain = mc.BallChain(
    spheres=6,
    sphere_diameter=3.175e-3,
    sphere_remanence=1.32,
    skin_youngs_modulus=42.7e3,
    skin_thickness=0.5e-3,
)
steps = [
    mc.Environment(field=mc.UniformField(strength=0.004, direction=(np.cos(a), 0.0, np.sin(a))))
    for a in np.radians([30.0, 60.0, 90.0])
]
scene = mc.Scene(chain, steps=steps, name="fit-example")

truth = mc.solve(replace(scene, robot=replace(chain, skin_youngs_modulus=60e3)))
rng = np.random.default_rng(1)
measured = [camera_centreline(eq.positions, eq.tip, rng) for eq in truth.steps]

result = mc.fit(
    scene, measured, parameters={"robot.skin_youngs_modulus": {"lower": 10e3, "upper": 200e3}}
)
print(f"status: {result.status}")
for p in result.parameters:  # value and standard deviation, arrays in the parameter's unit
    print(f"{p.name}: {p.value[0]:.4g} +- {p.std[0]:.2g} {p.unit} (started at {p.start[0]:.4g})")
print(
    f"mean error before {1e3 * result.before.mean:.3f} mm, after {1e3 * result.after.mean:.3f} mm"
)
result.plot().savefig("fit_measured.png", dpi=120)
print("figure: fit_measured.png")
