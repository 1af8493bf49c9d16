"""Wall times of the commands a user runs, start to exit, each in a new process.

    python scripts/bench_commands.py [--repeats 5] [--long-repeats 3] [--long] [--out FILE]

Each command runs ``--repeats`` times (the long ones ``--long-repeats`` times: a shared
machine's speed changes by a third from one minute to the next) with the compile cache as a
user's second run finds it (warm: every command is run once, untimed, and the background compiler it
queued is waited for, before the timed runs), and the
table gives the fastest and the median wall time with the 1-minute load average before each
run. The chain scenes of the long-chain goal (0.9 mm N52 spheres in a 0.05 mm Ecoflex skin,
all pairs, a uniform 10 mT field turned from 0 to 90 deg in ten 10 deg steps) are written to a
temporary folder; ``--long`` adds the 100-sphere one (minutes).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from magchain.bench.timing import machine_reference

ROOT = Path(__file__).resolve().parent.parent

CHAIN_SCENE = """name = "chain-{n}"
description = "{n} spheres of 0.9 mm, all pairs, 10 mT turned 0 -> 90 deg in 10 deg steps"

[robot]
design = "ball_chain"
spheres = {n}
sphere_diameter = 0.9e-3
sphere_remanence = 1.48
skin_youngs_modulus = 42.7e3
skin_thickness = 0.05e-3

[model]
fidelity = "full"
{steps}"""


def chain_scene(folder: Path, n: int) -> Path:
    """The long-chain goal's scene of ``n`` spheres (module doc), written into ``folder``."""
    import math

    steps = []
    for k in range(11):
        a = math.radians(10.0 * k)
        direction = f"[{math.cos(a):.12g}, {math.sin(a):.12g}, 0.0]"
        steps.append(
            f'\n[[steps]]\nlabel = "{10 * k} deg"\n'
            f"field = {{ strength = 0.01, direction = {direction} }}\n"
        )
    path = folder / f"chain_{n}.toml"
    path.write_text(CHAIN_SCENE.format(n=n, steps="".join(steps)))
    return path


def commands(folder: Path, long: bool) -> list[tuple[str, list[str], int]]:
    """(label, arguments after ``magchain``, repeats: 0 = the --repeats value, 1 = the
    --long-repeats value)."""
    out = folder / "out.json"
    rows = [
        ("solve, validation chain (5 steps)", ["solve", "problems/validation_down.toml"], 0),
        ("solve, 50-sphere chain (11 steps)", ["solve", str(chain_scene(folder, 50))], 1),
        ("workspace, design comparison", ["workspace", "problems/design_comparison.toml"], 1),
        ("navigate, 90 deg channel", ["navigate", "problems/channel_90.toml", "--no-progress"], 0),
        ("fit, validation shapes (4 parameters)", ["fit", "problems/validation_fit.toml"], 0),
    ]
    if long:
        scene = chain_scene(folder, 100)
        rows.insert(2, ("solve, 100-sphere chain (11 steps)", ["solve", str(scene), "--large"], 1))
    for _, args, _ in rows:
        args += ["--out", str(out)]
        if args[0] in ("workspace", "fit"):
            args.append("--quiet")
    return rows


def run(args: list[str]) -> tuple[float, int, float]:
    """Wall time, exit status and the load average before one run of ``magchain ARGS``."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # an installed package has its bytecode cached
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "magchain.cli", *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return time.perf_counter() - t0, done.returncode, load


def settle(marker: Path, timeout_s: float = 900.0) -> None:
    """Wait until the background compiler (``magchain.solve.codegen``, running while its
    ``marker`` exists) has emptied its queue: a user's second run finds the libraries the first
    one queued, and no compiler running."""
    t0 = time.perf_counter()
    while marker.exists() and time.perf_counter() - t0 < timeout_s:
        time.sleep(0.5)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--long-repeats", type=int, default=3, help="runs of the long commands")
    ap.add_argument("--long", action="store_true", help="also the 100-sphere chain")
    ap.add_argument("--out", default=str(ROOT / "bench" / "commands.md"))
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from magchain.outputs import write_text
    from magchain.solve.codegen import cache_dir

    marker = cache_dir() / "pending" / ".worker"

    reference = machine_reference()
    t_run = time.perf_counter()
    lines = [
        "| command | runs | fastest (s) | median (s) | exit | load before |",
        "|---|---:|---:|---:|---|---|",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        for label, cmd, repeats in commands(Path(tmp), args.long):
            run(cmd)  # the cache as a user's second run finds it
            settle(marker)
            count = args.repeats if repeats == 0 else args.long_repeats
            runs = [run(cmd) for _ in range(max(count, 1))]
            walls = [r[0] for r in runs]
            exits = ", ".join(sorted({str(r[1]) for r in runs}))
            loads = ", ".join(f"{r[2]:.1f}" for r in runs)
            shown = " ".join(c for c in cmd if not c.startswith(tmp))
            lines.append(
                f"| {label}: `magchain {shown}` | {len(runs)} | {min(walls):.2f} | "
                f"{statistics.median(walls):.2f} | {exits} | {loads} |"
            )
            print(lines[-1], flush=True)
    text = "\n".join(
        [
            f"Measured by `scripts/bench_commands.py{' --long' if args.long else ''}` in "
            f"{time.perf_counter() - t_run:.0f} s on {os.cpu_count()} cores ({reference}; at "
            f"the end: {machine_reference().removeprefix('machine reference: ')}): wall"
            " time of each "
            "command from start to exit in a new process, the compile cache warm (a user's "
            "second run). The chain scenes are those of the module doc.",
            "",
            *lines,
            "",
        ]
    )
    write_text(args.out, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
