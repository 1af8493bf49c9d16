"""A magnet trajectory for a list of tip targets.

The validation chain of the paper and its N52 magnet (problems/plan_validation.toml, here built in
code): each target is planned from the previous magnet pose and chain shape, so the poses form a
path the magnet can follow. The point-dipole model of the magnet is used ("full"); "auto" would
realize each plan on the exact cylinder field.
"""

import numpy as np

import magchain as mc

chain = mc.BallChain(
    spheres=10,
    sphere_diameter=3.175e-3,
    sphere_remanence=1.32,
    sphere_mass=0.13e-3,
    skin_youngs_modulus=42.7e3,
    skin_thickness=0.5e-3,
)
magnet = mc.Magnet(
    diameter=76.2e-3,
    length=38.1e-3,
    remanence=1.48,
    position=(0.35, 0.0, -0.05),
    direction=(1.0, 0.0, 0.0),
)
scene = mc.Scene(
    chain,
    steps=[mc.Environment(magnet=magnet, gravity=mc.Gravity())],
    plan=mc.PlanSettings(
        position_lower=(0.0, -0.25, -0.35),  # m: a box for the magnet centre
        position_upper=(0.45, 0.25, 0.0),
        tolerance=1e-4,  # m: a target counts as reached within 0.1 mm
    ),
    model=mc.ModelSettings(fidelity="full"),
)

# three tip targets (m) on a short arc beside the chain's plane
angles = np.radians([0.0, 20.0, 40.0])
targets = np.column_stack(
    [0.0257 + 0.0005 * np.sin(angles), 0.0031 * np.cos(angles), -0.0145 + 0.0005 * np.sin(angles)]
)
result = mc.plan(scene, targets=targets)
print(f"status: {result.status}")
for p in result.plans:
    c = 1e3 * p.pose.position
    print(
        f"target {np.round(1e3 * p.target, 2)} mm: {p.status}, tip error "
        f"{1e6 * p.tip_error:.1f} um, magnet at ({c[0]:.1f}, {c[1]:.1f}, {c[2]:.1f}) mm"
    )
result.plot().savefig("plan_trajectory.png", dpi=120)
with open("plan_trajectory.json", "w") as fh:
    fh.write(result.to_json())  # what `magchain plan --targets` writes
print("figure: plan_trajectory.png, JSON: plan_trajectory.json")
