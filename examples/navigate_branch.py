"""Steer a ball chain into a side branch of a channel: insertion on a tube, step by step.

A six-sphere chain (N42 spheres, 3.175 mm, 0.5 mm Ecoflex skin) on a 2.7 mm Pebax tube is pushed
into a 5 mm square channel that forks at 120 deg; a uniform 40 mT field follows the path to the
side branch (the `path` policy: along the branch the tip is in, turned toward the side branch
as the tip reaches the fork). The scene is given as a mapping with a scene file's keys. Every
value in SI.
"""

import magchain as mc

scene = {
    "name": "fork-120",
    "robot": {
        "design": "ball_chain",
        "spheres": 6,
        "sphere_diameter": 3.175e-3,  # m
        "sphere_remanence": 1.32,  # T
        "sphere_mass": 0.13e-3,  # kg
        "skin_youngs_modulus": 42.7e3,  # Pa
        "skin_thickness": 0.5e-3,  # m
    },
    "gravity": {"acceleration": [0.0, 0.0, -9.81]},  # m/s^2, presses the chain on the floor
    "field": {"strength": 0.04, "direction": [1.0, 0.0, 0.0]},  # T; the policy turns it
    "lumen": {
        "cross_section": "rectangle",
        "width": 5e-3,  # m
        "height": 5e-3,  # m
        "normal": [0.0, 0.0, 1.0],  # the plate's normal
        "entrance": "main",
        "branches": [
            {"name": "main", "points": [[-0.02, 0.0, 0.0], [0.0, 0.0, 0.0], [0.03, 0.0, 0.0]]},
            # leaves the main channel at the origin, 120 deg from the direction of insertion
            {"name": "side", "points": [[0.0, 0.0, 0.0], [-0.0125, 0.02165, 0.0]]},
        ],
    },
    "tube": {"outer_diameter": 2.7e-3, "inner_diameter": 1.9e-3, "youngs_modulus": 0.3e9},
    "insertion": {"start": 0.012, "stop": 0.034, "step": 1e-3, "stop_when_entered": True},
    "steer": {"target": "side", "depth": 8e-3},  # entered: the tip 8 mm into the side branch
}

result = mc.navigate(scene)
print(f"status: {result.status}, {len(result.steps)} steps")
for step in result.steps:
    print(
        f"inserted {1e3 * step.inserted:5.1f} mm: tip in {step.tip_branch or '-':4s}, "
        f"insertion force {1e3 * step.insertion_force:7.2f} mN, "
        f"{len(step.equilibrium.extra['contacts'])} wall contacts"
    )
result.plot().savefig("navigate_branch.png", dpi=120)
result.animate("navigate_branch.gif")
print("figures: navigate_branch.png, navigate_branch.gif")
