"""Benchmark of the whole QP control tick against Pink (issue 5, item 6; paper: Methods
"Quadratic Programming-based Control Policy: Formulation", Results "Control Policy
Evaluation": the QP runs on the external computer, Fig. S5, S8).

Our tick (``QPController.step``): closed-form kinematics, CasADi Jacobians,
collision broad phase and coal distances, QP data and solve, Python overhead;
construction excluded. The arm tracks a moving end-effector target (a 2 cm
circle, so every tick has a new QP) with every default constraint on: joint
position/velocity/acceleration bounds, 6 hinge rows per module, the reserved
self-collision rows (minimal pair set).

The peer: Pink (pin-pink, DAQP through qpsolvers) on a serial chain with the
same number of joints, generated as a URDF (per module: two revolute tilts and
one prismatic extension), an end-effector pose task plus a posture task,
configuration and velocity limits; its tick is ``solve_ik`` plus
``Configuration.integrate_inplace`` (which updates the forward kinematics).

Usage::

    pip install -e '.[bench]'
    python benchmarks/qp.py [--n 1 2 3 ... 10] [--plugins daqp qpoases ...] [--ticks 2000]
        [--json out.json]

Every contender at one n runs interleaved (chunks of 50 ticks in turn), so that the
load of a shared machine falls on all alike. Prints, per n and plugin: median and p99
tick [ms] (wall clock, and the p99 of the thread CPU time), and the ratio of our median
to Pink's at the same joint count.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from srlplan.backends.base import InterfaceCommand, JointState
from srlplan.control.config import QP_PLUGINS, default_controller_config
from srlplan.control.qp import QPController
from srlplan.io import atomic_write_text
from srlplan.modules.arm import ArmModel


def _stats(times: list[float], cpu: list[float]) -> dict:
    """Wall-clock median/p99 and the same of the thread's CPU time (which leaves out the
    ticks where the scheduler ran another process: on a shared 2-core machine those
    4 ms preemptions, not our code, set the wall-clock p99)."""
    a, c = np.asarray(times) * 1e3, np.asarray(cpu) * 1e3
    return {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)),
            "cpu_median_ms": float(np.median(c)), "cpu_p99_ms": float(np.percentile(c, 99))}


def srlplan_ticker(n: int, plugin: str):
    """A zero-argument function running one QPController tick (and a status counter).

    The arm tracks a 2 cm circle, so every tick solves a new QP; the measured
    state is the previous command (perfect tracking)."""
    arm = ArmModel(placement="back", modules=["strong"] * n)
    cfg = default_controller_config(arm, "autonomous", {})
    cfg = cfg.model_copy(update={"solver": cfg.solver.model_copy(update={"plugin": plugin})})
    ctrl = QPController(cfg)
    theta = np.full(3 * n, math.radians(45.0))
    theta[0] += 0.1
    box = {"state": JointState(0.0, theta, np.zeros(3 * n)), "k": 0}
    ctrl.reset(box["state"])
    centre = ctrl.ee_pose(box["state"])[:3, 3]
    dt = cfg.solver.dt
    statuses: dict[str, int] = {}

    def tick():
        state = box["state"]
        t = state.t
        target = centre + 0.02 * np.array([math.cos(t) - 1.0, math.sin(t), 0.0])
        out, info = ctrl.step(state, InterfaceCommand(kind="ee_pose", ee_position=target))
        statuses[info.status] = statuses.get(info.status, 0) + 1
        box["state"] = JointState(t + dt, out.theta_d, out.dtheta_d)

    return tick, statuses


def serial_chain_urdf(n: int) -> str:
    """URDF of an n-module serial peer: per module revolute x, revolute y, prismatic z."""
    links = ['<link name="base"/>']
    joints = []
    parent = "base"
    for i in range(n):
        for j, (kind, axis, lim, origin) in enumerate((
                ("revolute", "1 0 0", (-0.7, 0.7), "0 0 0.0327"),
                ("revolute", "0 1 0", (-0.7, 0.7), "0 0 0"),
                ("prismatic", "0 0 1", (0.0, 0.107), "0 0 0"))):
            name = f"m{i}_{j}"
            links.append(
                f'<link name="{name}"><inertial><mass value="0.08"/><origin xyz="0 0 0"/>'
                f'<inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/>'
                f'</inertial></link>')
            joints.append(
                f'<joint name="j_{name}" type="{kind}"><parent link="{parent}"/>'
                f'<child link="{name}"/><origin xyz="{origin}" rpy="0 0 0"/>'
                f'<axis xyz="{axis}"/><limit lower="{lim[0]}" upper="{lim[1]}" effort="1.4" '
                f'velocity="4.8"/></joint>')
            parent = name
    links.append('<link name="ee"/>')
    joints.append(f'<joint name="j_ee" type="fixed"><parent link="{parent}"/><child link="ee"/>'
                  '<origin xyz="0 0 0.0327"/></joint>')
    return '<?xml version="1.0"?>\n<robot name="peer">' + "".join(links + joints) + "</robot>"


def pink_ticker(n: int):
    """A zero-argument function running one Pink tick (solve_ik + integrate_inplace) for 3n
    joints, tracking the same 2 cm circle."""
    import pink
    import pinocchio as pin
    from pink.limits import ConfigurationLimit, VelocityLimit
    from pink.tasks import FrameTask, PostureTask

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp, "peer.urdf")
        path.write_text(serial_chain_urdf(n))
        model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    q = 0.5 * (model.lowerPositionLimit + model.upperPositionLimit)
    q[0] += 0.05
    conf = pink.Configuration(model, data, q)
    ee = FrameTask("ee", position_cost=1.0, orientation_cost=0.1)
    post = PostureTask(cost=1e-3)
    post.set_target(q.copy())
    limits = [ConfigurationLimit(model), VelocityLimit(model)]
    T0 = conf.get_transform_frame_to_world("ee")
    dt = 0.005
    box = {"t": 0.0}

    def tick():
        t = box["t"]
        target = T0.copy()
        target.translation = T0.translation + 0.02 * np.array([math.cos(t) - 1.0, math.sin(t), 0.0])
        ee.set_target(target)
        v = pink.solve_ik(conf, [ee, post], dt, solver="daqp", limits=limits, safety_break=False)
        conf.integrate_inplace(v, dt)
        box["t"] = t + dt

    return tick


def measure(tickers: dict, ticks: int, warmup: int = 200, chunk: int = 50) -> dict:
    """Time every ticker, interleaved in chunks so that the machine's load (a shared
    2-core machine) falls on all of them alike; returns name -> stats."""
    for fn in tickers.values():
        for _ in range(warmup):
            fn()
    wall = {k: [] for k in tickers}
    cpu = {k: [] for k in tickers}
    done = 0
    while done < ticks:
        m = min(chunk, ticks - done)
        for name, fn in tickers.items():
            for _ in range(m):
                c0, t0 = time.thread_time(), time.perf_counter()
                fn()
                wall[name].append(time.perf_counter() - t0)
                cpu[name].append(time.thread_time() - c0)
        done += m
    return {k: _stats(wall[k], cpu[k]) for k in tickers}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=list(range(1, 11)))
    ap.add_argument("--plugins", nargs="+", default=list(QP_PLUGINS), choices=QP_PLUGINS)
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--no-pink", action="store_true", help="skip the Pink peer")
    ap.add_argument("--json", type=Path, help="also write the results as JSON here")
    args = ap.parse_args(argv)
    if not args.no_pink:
        try:
            import daqp  # noqa: F401 - the bench extra, only for the Pink peer
            import pink  # noqa: F401
        except ImportError as exc:
            print(f"benchmarks/qp.py: the Pink peer needs {exc.name}, from the bench extra: "
                  "pip install -e '.[bench]' (or --no-pink to time srlplan's QP alone)",
                  file=sys.stderr)
            return 2
    results = []
    header = f"{'n':>3} {'joints':>6} {'plugin':>8} {'median ms':>10} {'p99 ms':>8} " \
             f"{'cpu p99':>8} {'pink ms':>8} {'pink p99':>8} {'ratio':>6}  status"
    print(header)
    for n in args.n:
        tickers, statuses = {}, {}
        for plugin in args.plugins:
            tickers[plugin], statuses[plugin] = srlplan_ticker(n, plugin)
        if not args.no_pink:
            tickers["pink"] = pink_ticker(n)
        res = measure(tickers, args.ticks)
        pink_res = res.get("pink")
        for plugin in args.plugins:
            r = res[plugin]
            ratio = r["median_ms"] / pink_res["median_ms"] if pink_res else float("nan")
            results.append({"n": n, "joints": 3 * n, "plugin": plugin, **r,
                            "status": dict(statuses[plugin]), "pink": pink_res,
                            "ratio_to_pink": ratio})
            pm = (f"{pink_res['median_ms']:8.3f} {pink_res['p99_ms']:8.3f}" if pink_res
                  else f"{'-':>8} {'-':>8}")
            print(f"{n:>3} {3 * n:>6} {plugin:>8} {r['median_ms']:10.3f} {r['p99_ms']:8.3f} "
                  f"{r['cpu_p99_ms']:8.3f} {pm} {ratio:6.2f}  {dict(statuses[plugin])}",
                  flush=True)
    if args.json:
        atomic_write_text(args.json, json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
