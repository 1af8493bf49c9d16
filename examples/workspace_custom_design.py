"""The workspace of a custom design: a 10 mm tip-magnet rod in a 40 mT field.

The field turns from the rod axis (+x) through +y to -x; boundary B is the tip at full length, C
the tip at 180 deg as the rod gets shorter. Coarse steps (5 lengths, 10 deg) keep it quick.
"""

import magchain as mc

rod = mc.TipMagnetRod(
    length=10e-3,  # m, magnet included
    outer_diameter=1e-3,  # m
    youngs_modulus=42.7e3,  # Pa (Ecoflex 00-30)
    magnet_diameter=0.9e-3,  # m
    magnet_length=1e-3,  # m
    magnet_remanence=1.48,  # T
)
result = mc.workspace(
    rod,
    field_strength=0.04,  # T
    lengths=[2e-3, 4e-3, 6e-3, 8e-3, 10e-3],  # m
    angle_step_deg=10.0,
    c_angle_step_deg=30.0,
    fidelity="s8",  # a coarse rod mesh: 8 segments
)
(ws,) = result.designs
print(
    f"area {1e6 * ws.area:.2f} mm^2, volume {1e9 * ws.volume:.1f} mm^3, "
    f"smallest turning radius {1e3 * ws.min_turning_radius:.2f} mm"
)
print(result.summary(), end="")
result.plot().savefig("workspace_custom_design.png", dpi=120)
print("figure: workspace_custom_design.png")
