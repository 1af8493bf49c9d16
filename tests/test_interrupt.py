"""Ctrl-C: the command stops promptly, exits 130, keeps the old output, leaves nothing behind.

Each test starts ``magchain`` as a subprocess on a workload that runs for tens of seconds, sends
it SIGINT once it is solving, and checks what is left. The time the command takes to stop is
bounded generously here (a hang guard on a loaded machine, not a measurement); the measured
latency is in ``bench/interrupt.md`` (``scripts/interrupt_latency.py``).
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OLD = '{"earlier": "result"}\n'
START_S = 2.0
"""Seconds the command gets before its start-up is checked (then: until it solves)."""
STOP_BOUND_S = 10.0
"""Hang guard: the command must be gone this long after SIGINT."""


def rotating_field_scene(steps: int) -> str:
    """A 10-sphere chain under a uniform field turning in the x-y plane, ``steps`` steps."""
    rows = [
        "[robot]\nspheres = 10\nsphere_diameter = 3.175e-3\nsphere_remanence = 1.32\n"
        "skin_youngs_modulus = 42.7e3\nskin_thickness = 0.5e-3\n"
        "[field]\nstrength = 0.02\ndirection = [1.0, 0.0, 0.0]\n"
    ]
    for k in range(steps):
        a = math.radians(170.0 * math.sin(0.05 * k))
        rows.append(
            f"[[steps]]\nfield = {{ direction = [{math.cos(a):.6f}, {math.sin(a):.6f}, 0.0] }}\n"
        )
    return "".join(rows)


def _children(pid: int) -> list[int]:
    """Process ids whose parent is ``pid`` (from /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == pid:
            out.append(int(entry.name))
    return out


def _working(pid: int, workers: int) -> bool:
    """The command is past its start-up: its ``workers`` processes exist, or (serial) it has
    loaded CasADi (the solvers come next; IPOPT's plugin only when a solve needs it)."""
    if workers:
        return len(_children(pid)) >= workers
    try:
        return "libcasadi" in (Path("/proc") / str(pid) / "maps").read_text()
    except OSError:
        return False


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _interrupt(tmp_path: Path, *argv: str, workers: int = 0) -> tuple[int, str, float, list[int]]:
    """Run ``magchain *argv``, wait until it works (and its ``workers`` processes exist), send
    SIGINT; (exit status, standard error, seconds to exit, child processes at the signal)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "magchain.cli", *argv],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(START_S)
    deadline = time.perf_counter() + 60.0
    while not _working(proc.pid, workers) and time.perf_counter() < deadline:
        time.sleep(0.2)  # a loaded machine: wait until it solves
    time.sleep(1.0)
    assert proc.poll() is None, "the workload finished before the interrupt"
    children = _children(proc.pid)
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=STOP_BOUND_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail(f"still running {STOP_BOUND_S} s after SIGINT")
    return proc.returncode, err, time.perf_counter() - t0, children


def _check_left(tmp_path: Path, out: Path, err: str, code: int, children: list[int]) -> None:
    assert code == 130, err
    assert err.strip().splitlines()[-1] == "magchain: interrupted", err
    assert "Traceback" not in err
    assert out.read_text() == OLD
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp files
    time.sleep(0.5)
    assert not [c for c in children if _alive(c)], "worker processes left running"


@pytest.mark.parametrize("workers", ["0", "2"])
def test_ctrl_c_stops_workspace(tmp_path, workers):
    out = tmp_path / "ws.json"
    out.write_text(OLD)
    code, err, _, children = _interrupt(
        tmp_path,
        "workspace",
        str(ROOT / "problems" / "design_comparison.toml"),
        "--out",
        str(out),
        "--workers",
        workers,
        "--quiet",
        workers=int(workers),
    )
    if workers == "2":
        assert len(children) >= 2  # the pool had started
    _check_left(tmp_path, out, err, code, children)


def test_ctrl_c_stops_solve(tmp_path):
    scene = tmp_path / "turning.toml"
    # 5000 steps: a solve long past the interrupt (900 took 3 s in all, start-up included)
    scene.write_text(rotating_field_scene(5000))
    out = tmp_path / "out.json"
    out.write_text(OLD)
    argv = ("solve", str(scene), "--large", "--out", str(out))
    code, err, _, children = _interrupt(tmp_path, *argv)
    _check_left(tmp_path, out, err, code, children)


def test_ctrl_c_stops_plan_trajectory(tmp_path):
    targets = tmp_path / "t.csv"
    lines = (ROOT / "problems" / "plan_circle.csv").read_text().splitlines()
    rows = [ln for ln in lines if ln[:1].isdigit() or ln[:1] == "-"]
    targets.write_text("\n".join(rows * 20) + "\n")
    out = tmp_path / "plan.json"
    out.write_text(OLD)
    code, err, _, children = _interrupt(
        tmp_path,
        "plan",
        str(ROOT / "problems" / "plan_validation.toml"),
        "--targets",
        str(targets),
        "--out",
        str(out),
    )
    _check_left(tmp_path, out, err, code, children)
