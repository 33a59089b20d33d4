"""The cup on the serial arm beside the simulator (issue 11, item 2): figures side by side.

Paper: Results "Control Policy Evaluation", Fig. 5 (the torso orientation came from motion
capture; here from the board's IMU, MOUNT_IMU, emulated on a pty, or the sim's wearer).

    python benchmarks/mount_serial.py [--repeats 1] [--skip-experiment] [--skip-run]

1. ``srlplan experiment cup-stabilization`` on sim and with ``--hardware robogami-serial``
   (the emulated board started by the command, its IMU and joints on the Fig. 5B wearer):
   roll and pitch error of the end effector, mean / std / max [deg].
2. The user's path: ``srlplan solve tasks/cup.yaml``, then ``srlplan run plan.yaml`` for 5 s
   on sim and on robogami-serial (``srlplan emulate --modules 2`` on a pty, ``--observer
   board-imu``): max task errors, ticks beyond the orientation tolerance, safety events.

Each command is its own process, as run by a user. Real-time runs on a loaded machine can
fault (a process descheduled past the 25 ms stale-state timeout): such a run is reported
as such, not averaged in.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _srlplan(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "srlplan", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT)


def _load() -> str:
    return Path("/proc/loadavg").read_text().split()[0] if Path("/proc/loadavg").exists() else "?"


def experiment(repeats: int) -> None:
    print("srlplan experiment cup-stabilization  (abs. error, deg: mean / std / max)")
    for hardware in ["sim"] + ["robogami-serial"] * repeats:
        t0 = time.monotonic()
        p = _srlplan("experiment", "cup-stabilization", "--hardware", hardware, "--json")
        wall = time.monotonic() - t0
        if p.returncode != 0:
            last = (p.stderr.strip().splitlines() or ["?"])[-6:]
            print(f"  {hardware:16} FAILED (exit {p.returncode}, load {_load()}): "
                  + " | ".join(last))
            continue
        m = json.loads(p.stdout)
        cells = "   ".join(f"{a[:-4]} {m[a]['mean']:5.2f} / {m[a]['std']:5.2f} / {m[a]['max']:5.2f}"
                           for a in ("roll_deg", "pitch_deg"))
        print(f"  {hardware:16} {cells}   ({wall:.0f} s wall, load {_load()})")


def run(repeats: int) -> None:
    tmp = Path(tempfile.mkdtemp())
    plan = tmp / "plan.yaml"
    p = _srlplan("solve", str(ROOT / "tasks" / "cup.yaml"), "--out", str(plan))
    if p.returncode != 0:
        raise SystemExit(p.stderr)
    print("srlplan run plan.yaml --duration 5  (tasks/cup.yaml)")
    runs = [("sim", None)] + [("robogami-serial", "board-imu")] * repeats
    for hardware, observer in runs:
        emu = None
        args = ["run", str(plan), "--hardware", hardware, "--duration", "5", "--json", "--no-log"]
        if hardware != "sim":
            link = tmp / "L"
            emu = subprocess.Popen([sys.executable, "-m", "srlplan", "emulate", "--modules", "2",
                                    "--link", str(link), "--duration", "120"],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            emu.stdout.readline()
            args += ["--port", str(link), "--observer", observer]
        p = _srlplan(*args)
        if emu is not None:
            emu.send_signal(signal.SIGTERM)
            emu.communicate(timeout=30)
        s = json.loads(p.stdout[p.stdout.index("{"):]) if "{" in p.stdout else {}
        err = s.get("max_task_error", {})
        print(f"  {hardware:16} exit {p.returncode}  ticks {s.get('ticks')}  stopped by "
              f"{s.get('stopped_by')}  keep_orientation {err.get('keep_orientation', float('nan')):.4f} rad"
              f"  ee_position {err.get('ee_position', float('nan')):.4f} m  beyond tolerance "
              f"{s.get('orientation_ticks_beyond')}  safety {s.get('safety_events')}  "
              f"solver failures {s.get('solver_failures')}  overruns {s.get('overruns')}  "
              f"(load {_load()})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=1, help="serial runs of each (default 1)")
    ap.add_argument("--skip-experiment", action="store_true")
    ap.add_argument("--skip-run", action="store_true")
    a = ap.parse_args()
    if not a.skip_run:
        run(a.repeats)
    if not a.skip_experiment:
        experiment(a.repeats)


if __name__ == "__main__":
    main()
