"""Hold latency after SIGTERM (issue 11 item 3): `srlplan run` as a user starts it, stopped
by SIGTERM (what systemd, `docker stop` and `timeout` send) while the loop ticks.

    python benchmarks/stop_latency.py [--repeats 5] [--hardware sim robogami-serial]

Per run: `srlplan run PLAN --duration 0 --log ...` in its own process (the serial one
against `srlplan emulate` in another process, over a real pty), SIGTERM once the loop has
ticked for ~0.5 s. Reported (median / max over the repeats, ms):

* host: from the signal handler to the hold command written to the backend (the log's
  ``stop`` record, ``hold_sent_s - requested_s``);
* board (robogami-serial only): from the SIGTERM sent to the emulated board's ``disable``
  event, i.e. the ENABLE off that follows the hold command: the board holds from then on
  (system-wide monotonic clock, printed by `srlplan emulate` at exit);
* exit: from the SIGTERM sent to the run's process having exited (log closed).

The plan: chest, two strong modules, autonomous, holding its posture.
"""

from __future__ import annotations

import argparse
import json
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHEST = [[0.0, 0.0, 1.0, 0.19], [0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 1.3], [0.0, 0.0, 0.0, 1.0]]


def make_plan(folder: Path) -> Path:
    from srlplan.control.config import default_controller_config
    from srlplan.modules.arm import ArmModel
    from srlplan.planner.plan import Plan, PlanChoice, plan_yaml
    from srlplan.planner.schema import Region

    arm = ArmModel(placement="chest", modules=["strong", "strong"])
    region = Region.model_validate({"name": "front", "kind": "non-collaborative", "frame": "wearer",
                                    "shape": {"type": "sphere", "center_m": [0.45, 0.0, 1.3],
                                              "radius_m": 0.05}})
    plan = Plan(srlplan=1, task="stop-latency", body="average",
                chosen=PlanChoice(placement="chest", n=2, modules=arm.modules,
                                  autonomy="autonomous", rule="benchmark", mount_pose=CHEST),
                regions=[region], controller=default_controller_config(arm, "autonomous", {}))
    path = folder / "plan.yaml"
    path.write_text(plan_yaml(plan))
    return path


def one_run(plan: Path, folder: Path, hardware: str) -> dict:
    emu = None
    extra = ["--hardware", hardware]
    if hardware == "robogami-serial":
        link = folder / "robogami"
        emu = subprocess.Popen([sys.executable, "-m", "srlplan", "emulate", "--kinds",
                                "strong,strong", "--link", str(link), "--duration", "120",
                                "--joystick", "still"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        emu.stdout.readline()
        extra += ["--port", str(link)]
    runs = folder / "runs"
    runs.mkdir(exist_ok=True)
    log = runs / "run.jsonl"
    log.unlink(missing_ok=True)
    proc = subprocess.Popen([sys.executable, "-m", "srlplan", "run", str(plan), "--duration", "0",
                             "--log", str(log), "--json", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            tmp = [p for p in runs.iterdir() if p.suffix == ".tmp"]
            if tmp and tmp[0].stat().st_size > 0:
                break
            if proc.poll() is not None:
                raise RuntimeError(proc.communicate())
            time.sleep(0.01)
        time.sleep(0.5)
        t_kill = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
        t_exit = time.monotonic()
    finally:
        if proc.poll() is None:
            proc.kill()
    out_row = {"rc": proc.returncode, "exit_s": t_exit - t_kill}
    stop = [json.loads(x) for x in log.read_text().splitlines()][-2]
    out_row["host_s"] = stop["hold_sent_s"] - stop["requested_s"]
    if emu is not None:
        emu.send_signal(signal.SIGTERM)
        _, eerr = emu.communicate(timeout=20)
        line = next(x for x in eerr.splitlines() if x.startswith("emulator events:"))
        times = [float(t) for k, t in re.findall(r"(\w+)@([0-9.]+)", line) if k == "disable"]
        after = [t for t in times if t >= t_kill]
        out_row["board_s"] = after[0] - t_kill if after else None
    return out_row


def _ms(values: list[float]) -> str:
    return f"{1e3 * statistics.median(values):6.2f} / {1e3 * max(values):6.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--hardware", nargs="+", default=["sim", "robogami-serial"])
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        plan = make_plan(Path(tmp))
        print(f"hold latency after SIGTERM, {args.repeats} runs each, median / max [ms]")
        for hw in args.hardware:
            rows = [one_run(plan, Path(tmp), hw) for _ in range(args.repeats)]
            assert all(r["rc"] == 143 for r in rows), rows
            line = f"{hw:16} host (handler -> hold written) {_ms([r['host_s'] for r in rows])}"
            if hw == "robogami-serial":
                board = [r["board_s"] for r in rows]
                line += (f"; board (SIGTERM -> holding) {_ms(board)}" if None not in board
                         else "; board: no disable event seen")
            line += f"; process exit {_ms([r['exit_s'] for r in rows])}"
            print(line)


if __name__ == "__main__":
    main()
