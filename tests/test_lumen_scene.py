"""``[lumen]`` in scene files and branch CSV files: what is read, and every bad lumen as exit 2
naming the key; ``magchain solve`` on a lumen scene writes each step's contacts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from magchain.cli import main
from magchain.errors import InputError
from magchain.lumen.parse import read_branch_csv
from magchain.scene_io import load_scene

HEAD = """\
name = "in-a-channel"
[robot]
spheres = 5
sphere_diameter = 3.175e-3
sphere_remanence = 1.32
skin_youngs_modulus = 42.7e3
skin_thickness = 0.3e-3
[field]
strength = 0.02
direction = [0.0, 1.0, 0.0]
"""

LUMEN = """\
[lumen]
cross_section = "rectangle"
width = 5e-3
height = 5e-3
normal = [0.0, 0.0, 1.0]
entrance = "main"
[[lumen.branches]]
name = "main"
points = [[-0.01, 0.0, 0.0], [0.0, 0.0, 0.0], [0.04, 0.0, 0.0]]
[[lumen.branches]]
name = "side"
points = [[0.0, 0.0, 0.0], [-0.0283, 0.0283, 0.0]]
"""


def write(tmp_path, text, name="scene.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_lumen_table_is_read(tmp_path):
    scene = load_scene(write(tmp_path, HEAD + LUMEN))
    lum = scene.lumen
    assert lum.names == ("main", "side")
    assert lum.branch("side").parent == "main"
    assert lum.width == 5e-3 and lum.entrance == "main"


def test_solve_writes_contacts_per_step(tmp_path, capsys):
    path = write(tmp_path, HEAD + LUMEN)
    out = tmp_path / "out.json"
    assert main(["solve", str(path), "--out", str(out)]) == 0
    steps = json.loads(out.read_text())["steps"]
    contacts = steps[0]["contacts"]
    assert contacts and all(c["branch"] == "main" for c in contacts)
    for c in contacts:
        assert c["force"][1] < 0.0  # the field lifts the chain; the +y wall pushes back
    pos = np.asarray(steps[0]["positions"])
    assert np.max(pos[1:, 1]) <= 0.5 * 5e-3 - 0.5 * 3.175e-3 + 1e-9


def test_circle_branch_from_csv(tmp_path):
    (tmp_path / "vessel.csv").write_text(
        "r,x,y,z\n2e-3,0,0,0\n2e-3,0.02,0,0\n1.8e-3,0.04,0.005,0\n"
    )
    text = HEAD + (
        '[lumen]\ncross_section = "circle"\n[[lumen.branches]]\nname = "v"\ncsv = "vessel.csv"\n'
    )
    scene = load_scene(write(tmp_path, text))
    b = scene.lumen.branch("v")
    np.testing.assert_allclose(b.radii, [2e-3, 2e-3, 1.8e-3])
    np.testing.assert_allclose(b.points[2], [0.04, 0.005, 0.0])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("x,y\n0,0\n", ":1"),
        ("x,y,z,q\n0,0,0,1\n", ":1"),
        ("x,y,z\n0,0,0\n1,0\n", ":3"),
        ("x,y,z\n0,0,0\n1,0,abc\n", ":3"),
        ("x,y,z\n0,0,0\n1,0,nan\n", ":3"),
        ("x,y,z,r\n0,0,0,1e-3\n1,0,0,-1e-3\n", ":3"),
        ("x,y,z\n0,0,0\n0,0,0\n", "degenerate"),
    ],
)
def test_bad_csv_names_the_line(tmp_path, text, message):
    path = tmp_path / "b.csv"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        read_branch_csv(path, "b")
    assert message in str(err.value)


BAD = [
    (LUMEN.replace('cross_section = "rectangle"', 'cross_section = "oval"'), "lumen.cross_section"),
    (LUMEN.replace("width = 5e-3", "width = -5e-3"), "lumen.width"),
    (LUMEN.replace("width = 5e-3", "width = nan"), "lumen.width"),
    (LUMEN.replace("width = 5e-3", "width = 3e-3"), "lumen.width"),  # narrower than 3.175 mm
    (LUMEN.replace("height = 5e-3\n", ""), "lumen.height"),
    (LUMEN.replace("entrance = ", "colour = "), "lumen.colour"),
    (LUMEN.replace('entrance = "main"', 'entrance = "nope"'), "lumen.entrance"),
    (LUMEN.replace('name = "side"', 'name = "side"\nwidth = 1'), "lumen.branches[1].width"),
    (
        LUMEN.replace("[[0.0, 0.0, 0.0], [-0.0283", "[[0.0, 0.01, 0.0], [-0.0283"),
        "lumen.branches[1].points[0]",
    ),
    (
        LUMEN.replace("[0.0, 0.0, 0.0], [0.04, 0.0, 0.0]]", "[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]"),
        "lumen.branches[0].points[2]",
    ),
    (LUMEN.replace("[0.04, 0.0, 0.0]", "[0.04, 0.0, inf]"), "lumen.branches[0].points[2][2]"),
    (LUMEN.replace("[0.04, 0.0, 0.0]", "[0.04, 0.0, 0.01]"), "lumen.branches[0].points[2]"),
    (LUMEN + "[base]\nposition = [0.0, 0.002, 0.0]\n", "base.position"),
    (LUMEN + "[base]\nposition = [0.1, 0.0, 0.0]\n", "base.position"),
    (LUMEN.replace('name = "main"\n', ""), "lumen.branches[0].name"),
    (LUMEN.replace("[[lumen.branches]]", "[[lumen.branch]]"), "lumen.branch"),
]


@pytest.mark.parametrize(("lumen", "key"), BAD)
def test_bad_lumen_is_exit_2_naming_the_key(tmp_path, capsys, lumen, key):
    path = write(tmp_path, HEAD + lumen)
    assert main(["solve", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{path}: {key}:" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
