"""How fast Ctrl-C stops each command: SIGINT to ``magchain`` while it solves, time to exit.

Runs every case ``--repeats`` times (default 5), checks the exit status (130) and that the old
output is untouched, and writes ``bench/interrupt.md`` (median and largest latency, machine
load). Usage: ``python scripts/interrupt_latency.py [--repeats N] [--out FILE.md]``.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OLD = '{"earlier": "result"}\n'


def _turning_scene(steps: int) -> str:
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


def _children(pid: int) -> int:
    n = 0
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    n += 1
            except OSError:
                pass
    return n


def _working(pid: int, workers: int) -> bool:
    """Past start-up: the workers exist, or (serial) the IPOPT plugin is loaded."""
    if workers:
        return _children(pid) >= workers
    try:
        return "nlpsol_ipopt" in (Path("/proc") / str(pid) / "maps").read_text()
    except OSError:
        return False


def one(argv: list[str], tmp: Path, workers: int) -> tuple[int, float, bool]:
    out = tmp / "out.json"
    out.write_text(OLD)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "magchain.cli", *argv, "--out", str(out)],
        cwd=tmp, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    time.sleep(2.0)
    while not _working(proc.pid, workers):
        time.sleep(0.2)
    time.sleep(1.0)
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=30)
    dt = time.perf_counter() - t0
    clean = out.read_text() == OLD and not [p for p in tmp.iterdir() if p.name.startswith(".")]
    return proc.returncode, dt, clean


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "interrupt.md")
    args = ap.parse_args()
    ws = str(ROOT / "problems" / "design_comparison.toml")
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        (tmp / "turning.toml").write_text(_turning_scene(900))
        cases = [
            ("solve, 900 steps", ["solve", str(tmp / "turning.toml")], 0),
            ("workspace, serial (--workers 0)", ["workspace", ws, "--workers", "0", "--quiet"], 0),
            ("workspace, 2 workers", ["workspace", ws, "--workers", "2", "--quiet"], 2),
        ]
        rows = []
        for name, argv, workers in cases:
            runs = []
            for _ in range(args.repeats):
                work = tmp / "run"
                work.mkdir()
                runs.append(one(argv, work, workers))
                for p in work.iterdir():
                    p.unlink()
                work.rmdir()
            times = [r[1] for r in runs]
            ok = all(r[0] == 130 and r[2] for r in runs)
            rows.append((name, statistics.median(times), max(times), ok))
            print(
                f"{name}: median {statistics.median(times):.2f} s, max {max(times):.2f} s, ok={ok}"
            )
    load = os.getloadavg()
    lines = [
        "# Ctrl-C latency",
        "",
        f"`python scripts/interrupt_latency.py --repeats {args.repeats}`: SIGINT 1 s after the "
        "command is solving (its workers exist, or it has built an IPOPT solver), time until "
        "the process has exited; every run checked for exit "
        f"status 130, the old output intact and no temporary file. Load average at the end: "
        f"{load[0]:.1f}, {load[1]:.1f}, {load[2]:.1f} (2 cores).",
        "",
        "| command | median (s) | largest (s) | exit 130, output kept, no temp file |",
        "|---|---|---|---|",
        *[f"| {n} | {m:.2f} | {x:.2f} | {'yes' if ok else 'NO'} |" for n, m, x, ok in rows],
        "",
    ]
    args.out.write_text("\n".join(lines))


if __name__ == "__main__":
    main()
