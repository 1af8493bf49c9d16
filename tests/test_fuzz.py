"""Property-based robustness of the command line (Hypothesis).

Scenes and arguments are generated valid, out of range, of the wrong type and as malformed
bytes; whatever they are, ``magchain`` must exit 0, 1 or 2 (never an internal error or a
traceback), within a time bound, and a failed run must leave the pre-existing output as it
was (exit 2), or replace it with a complete JSON result (exit 1, a solve that did not converge
is data). The commands run in-process (``magchain.cli.main``); robots are drawn from a few
designs so that the solver cache keeps the run short.
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from magchain.cli import main

OLD = '{"earlier": "result"}\n'
TIME_BOUND_S = 60.0
"""Hang guard for one command (an example takes well under a second when nothing is wrong)."""

PLAN = Path(__file__).resolve().parents[1] / "problems" / "plan_validation.toml"

FUZZ = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    derandomize=True,
)

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
anything_numeric = st.one_of(
    finite,
    st.sampled_from([0.0, -1.0, 1e300, -1e300, 1e-300, float("inf"), float("nan"), 1e6, 1e-12]),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
)
wrong_type = st.sampled_from(['"3"', "true", "[1, 2]", "{ a = 1 }", "1979-05-27", '""', "[]"])


def _toml(v: object) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    return str(v)


@st.composite
def valid_scene(draw) -> dict[str, dict[str, str]]:
    """A small scene as {table: {key: TOML value}} (a few robots, any loads)."""
    robot = {
        "spheres": str(draw(st.sampled_from([2, 3]))),
        "sphere_diameter": draw(st.sampled_from(["3.175e-3", "1e-3"])),
        "sphere_remanence": draw(st.sampled_from(["1.32", "0.5"])),
    }
    if draw(st.booleans()):
        robot.update(sphere_mass="1e-4", skin_youngs_modulus="42.7e3", skin_thickness="0.3e-3")
    angle = draw(st.floats(0.0, 2 * math.pi))
    scene = {
        "robot": robot,
        "field": {
            "strength": _toml(draw(st.floats(0.0, 0.1))),
            "direction": f"[{math.cos(angle)!r}, {math.sin(angle)!r}, 0.0]",
        },
        "model": {"fidelity": '"full"'},
    }
    if draw(st.booleans()):
        scene["gravity"] = {"acceleration": "[0.0, 0.0, -9.81]"}
    if draw(st.booleans()):
        x = draw(st.floats(0.03, 0.3))
        scene["magnet"] = {
            "diameter": "0.01",
            "length": "0.01",
            "remanence": "1.4",
            "position": f"[{x!r}, 0.0, -0.02]",
            "direction": "[1.0, 0.0, 0.0]",
        }
    return scene


def render(scene: dict[str, dict[str, str]]) -> str:
    return "".join(
        f"[{table}]\n" + "".join(f"{k} = {v}\n" for k, v in keys.items())
        for table, keys in scene.items()
    )


@st.composite
def scene_bytes(draw) -> bytes:
    """A valid scene, or one with a value out of range, of the wrong type, a key missing or
    unknown, or with its bytes damaged."""
    scene = draw(valid_scene())
    kind = draw(st.sampled_from(["valid", "value", "type", "missing", "unknown", "bytes"]))
    table = draw(st.sampled_from(sorted(scene)))
    key = draw(st.sampled_from(sorted(scene[table])))
    if kind == "value":
        scene[table][key] = _toml(draw(anything_numeric))
    elif kind == "type":
        scene[table][key] = draw(wrong_type)
    elif kind == "missing":
        del scene[table][key]
    elif kind == "unknown":
        scene[table]["colour"] = '"red"'
    data = render(scene).encode()
    if kind == "bytes":
        at = draw(st.integers(0, len(data)))
        junk = draw(st.binary(min_size=1, max_size=8))
        if draw(st.booleans()):
            data = data[:at] + junk + data[at:]
        else:
            data = data[:at] + data[at + len(junk) :]
    return data


def _check(capsys, argv: list[str], out: Path) -> int:
    t0 = time.perf_counter()
    code = main(argv)
    elapsed = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert code in (0, 1, 2), err
    assert "Traceback" not in err and "internal error" not in err, err
    assert elapsed < TIME_BOUND_S
    if code == 2:
        assert len(err.strip().splitlines()) == 1, err
        assert out.read_text() == OLD
    else:
        data = json.loads(out.read_text())
        assert data["steps"] if "steps" in data else data
    return code


@FUZZ
@given(data=scene_bytes(), plot=st.sampled_from([None, "fig.png", "fig.xyz", "fig", "no/fig.png"]))
def test_solve_never_crashes_and_keeps_old_output(capsys, data, plot):
    with tempfile.TemporaryDirectory() as tmp:
        scene, out = Path(tmp) / "scene.toml", Path(tmp) / "out.json"
        scene.write_bytes(data)
        out.write_text(OLD)
        argv = ["solve", str(scene), "--out", str(out)]
        if plot is not None:
            argv += ["--plot", str(Path(tmp) / plot)]
        code = _check(capsys, argv, out)
        if plot in ("fig.xyz", "fig", "no/fig.png"):
            assert code == 2
        leftovers = [p.name for p in Path(tmp).iterdir() if p.name.startswith(".")]
        assert not leftovers


target_word = st.one_of(
    finite.map(repr),
    st.sampled_from(["nan", "inf", "1e300", "x", "", "0x10", "1,2", "--out"]),
)


@FUZZ
@given(
    target=st.lists(target_word, min_size=0, max_size=4),
    csv=st.one_of(
        st.none(),
        st.binary(max_size=60),
        st.lists(target_word, max_size=6).map(",".join).map(str.encode),
    ),
)
def test_plan_arguments_never_crash(capsys, target, csv):
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.json"
        out.write_text(OLD)
        argv = ["plan", str(PLAN), "--out", str(out), "--target", *target]
        if csv is not None:
            path = Path(tmp) / "t.csv"
            path.write_bytes(csv)
            argv += ["--targets", str(path)]
        if len(target) == 3 and csv is None and all(_plannable(w) for w in target):
            return  # a real plan: covered by the planning tests, too slow here
        try:
            code = _check(capsys, argv, out)
        except SystemExit as stop:  # argparse: a usage error
            assert stop.code == 2
            assert "Traceback" not in capsys.readouterr().err
            assert out.read_text() == OLD
            return
        assert code == 2


def _plannable(word: str) -> bool:
    try:
        return math.isfinite(float(word)) and abs(float(word)) <= 100.0
    except ValueError:
        return False
