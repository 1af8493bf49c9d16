"""Build a scene in code, solve it, print the tips and save a figure.

A ten-sphere chain (N42 spheres, 3.175 mm, in a 0.5 mm Ecoflex skin) clamped at the origin along
+x, under gravity, with an N52 cylinder magnet moved below it in three steps. Every value in SI.
"""

import magchain as mc

chain = mc.BallChain(
    spheres=10,
    sphere_diameter=3.175e-3,  # m
    sphere_remanence=1.32,  # T (or sphere_moment in A m^2)
    sphere_mass=0.13e-3,  # kg
    skin_youngs_modulus=42.7e3,  # Pa
    skin_thickness=0.5e-3,  # m
)
magnet = mc.Magnet(
    diameter=76.2e-3,  # m
    length=38.1e-3,  # m
    remanence=1.48,  # T
    position=(0.35, 0.0, -0.05),  # m
    direction=(1.0, 0.0, 0.0),  # dipole direction
)
gravity = mc.Gravity(acceleration=(0.0, 0.0, -9.81))
centres = [(0.35, 0.0, -0.05), (0.275, 0.0, -0.07), (0.22, 0.0, -0.125)]  # m
steps = [
    mc.Environment(magnet=magnet.moved(position=c), gravity=gravity, label=f"magnet at {c}")
    for c in centres
]
# "auto": the cheapest model rung within 10 um, here the exact field of the cylinder magnet
scene = mc.Scene(chain, steps=steps, name="in-code", model=mc.ModelSettings(fidelity="auto"))

result = mc.solve(scene)
for step, eq in zip(scene.steps, result.steps, strict=True):
    tip_mm = 1e3 * eq.tip
    print(
        f"{step.label}: tip ({tip_mm[0]:.2f}, {tip_mm[1]:.2f}, {tip_mm[2]:.2f}) mm, "
        f"stable {eq.stable}, energy {eq.energy['total']:.3e} J"
    )
print(
    f"model: {result.model['name']}, estimated error {1e6 * result.model['estimated_error']:.1f} um"
)
result.plot().savefig("solve_in_code.png", dpi=120)
print("figure: solve_in_code.png")
