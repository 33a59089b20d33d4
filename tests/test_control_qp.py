"""QP control policy (issue 5 items 2 and the solver side of 7)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from srlplan.backends.base import InterfaceCommand, JointState
from srlplan.control.collision import SelfCollisionModel
from srlplan.control.config import QP_PLUGINS, ControllerConfig, default_controller_config, \
    joint_limit_arrays
from srlplan.control.qp import QPController
from srlplan.errors import SrlplanInputError
from srlplan.modules.arm import ArmModel
from srlplan.modules.kinematics import arm_transforms
from srlplan.modules.legs import hinge_constraints

DT = 0.005


def make(modules, hints=None, jit=False, **solver):
    arm = ArmModel(placement="back", modules=list(modules))
    cfg = default_controller_config(arm, "autonomous", hints or {})
    d = cfg.model_dump()
    d["solver"].update(jit=jit, **solver)
    return QPController(ControllerConfig.model_validate(d))


def rot(axis, a):
    c, s = math.cos(a), math.sin(a)
    R = {"x": [[1, 0, 0], [0, c, -s], [0, s, c]], "y": [[c, 0, s], [0, 1, 0], [-s, 0, c]]}[axis]
    M = np.eye(4)
    M[:3, :3] = R
    return M


def run(ctrl, state, cmd_at, ticks, mount_at=None):
    """Perfect tracking: the next measured state is the command."""
    infos = []
    for k in range(ticks):
        t = state.t
        mount = None if mount_at is None else mount_at(t)
        state = JointState(t, state.theta, state.dtheta, mount=mount)
        cmd, info = ctrl.step(state, cmd_at(t))
        infos.append(info)
        state = JointState(t + DT, cmd.theta_d, cmd.dtheta_d, mount=mount)
    return state, infos


@pytest.fixture(scope="module")
def ctrl3():
    return make(["strong", "strong", "lightweight"], jit=True)


def test_drives_end_effector_to_reachable_target(ctrl3):
    specs = ctrl3.config.arm.specs()
    goal_theta = np.radians([30, 60, 45, 50, 40, 35, 45, 45, 60])
    target = arm_transforms(goal_theta.reshape(3, 3), specs)[-1][:3, 3]
    s0 = JointState(0.0, np.full(9, math.radians(45)), np.zeros(9))
    ctrl3.reset(s0)
    cmd = InterfaceCommand(kind="ee_pose", ee_position=target)
    state, infos = run(ctrl3, s0, lambda t: cmd, 600)
    err = np.array([i.task_errors["ee_position"] for i in infos])
    assert {i.status for i in infos} == {"ok"}
    assert err[0] > 0.02
    assert err[-1] < 1e-4                     # converged
    assert np.all(np.diff(err[::20]) < 1e-9)  # and decreasing along the way
    final = arm_transforms(state.theta.reshape(3, 3), specs)[-1][:3, 3]
    assert np.linalg.norm(final - target) < 1e-4
    assert max(i.task_errors["loop_closure"] for i in infos) < 1e-9
    assert all(i.solve_time_s > 0 for i in infos)


@pytest.mark.parametrize("axis", ["y", "x"])
def test_keep_level_holds_tip_level_while_mount_tilts(axis):
    ctrl = make(["strong", "strong"], hints={"object": "cup"})
    s0 = JointState(0.0, np.full(6, math.radians(45)), np.zeros(6), mount=np.eye(4))
    ctrl.reset(s0)
    tilt = lambda t: rot(axis, math.radians(40) * math.sin(2 * math.pi * t / 4.0))  # noqa: E731
    state, infos = run(ctrl, s0, lambda t: InterfaceCommand(kind="hold"), 800, tilt)
    level = np.degrees([i.task_errors["keep_orientation"] for i in infos])
    assert {i.status for i in infos} == {"ok"}
    assert level.max() < 1.0
    # the tool's world z really is vertical while the mount is tilted
    T = ctrl.ee_pose(JointState(0, state.theta, state.dtheta, mount=tilt(state.t - DT)),
                     frame="world")
    assert T[2, 2] > math.cos(math.radians(1.0))
    # and the mount was tilted by tens of degrees meanwhile
    assert abs(math.degrees(math.acos(tilt(3.0)[2, 2]))) > 30
    # without keep-level the tip tilts with the wearer
    free = make(["strong", "strong"])
    free.reset(s0)
    end, infos_free = run(free, s0, lambda t: InterfaceCommand(kind="hold"), 300, tilt)
    assert "keep_orientation" not in infos_free[-1].task_errors  # not a task there
    T = free.ee_pose(JointState(0, end.theta, end.dtheta, mount=tilt(end.t - DT)), frame="world")
    assert math.degrees(math.acos(T[2, 2])) > 20  # tilt(1.5 s) = 28 deg


def test_world_frame_target_compensates_mount_motion():
    ctrl = make(["strong", "strong"])
    s0 = JointState(0.0, np.full(6, math.radians(45)), np.zeros(6), mount=np.eye(4))
    ctrl.reset(s0)
    goal = ctrl.ee_pose(s0, frame="world")[:3, 3]

    def shift(t):
        M = np.eye(4)
        M[:3, 3] = [0.02 * math.sin(2 * math.pi * t), 0.0, 0.0]
        return M

    cmd = InterfaceCommand(kind="ee_pose", frame="world", ee_position=goal)
    state, infos = run(ctrl, s0, lambda t: cmd, 400, shift)
    err = [i.task_errors["ee_position"] for i in infos]
    assert max(err[100:]) < 2e-3  # the arm moves against the 2 cm wearer sway


limits_cmd = st.fixed_dictionaries({
    "kind": st.sampled_from(["ee_pose", "ee_velocity", "joint_position", "joint_velocity",
                             "hold"]),
    "x": st.lists(st.floats(-1.0, 1.0), min_size=9, max_size=9),
    "scale": st.sampled_from([0.01, 0.3, 3.0, 50.0]),
    "frame": st.sampled_from(["base", "world"]),
    "tilt": st.floats(-1.2, 1.2),
})


@settings(max_examples=25, deadline=None)
@given(cmds=st.lists(limits_cmd, min_size=1, max_size=4),
       start=st.lists(st.floats(math.radians(5.5), math.radians(84.5)), min_size=9, max_size=9))
def test_solution_respects_joint_velocity_acceleration_and_hinge_limits(ctrl3, cmds, start):
    lo, hi, vmax, amax = joint_limit_arrays(ctrl3.config)
    specs = ctrl3.config.arm.specs()
    state = JointState(0.0, np.clip(start, lo, hi), np.zeros(9))
    ctrl3.reset(state)
    prev = np.zeros(9)
    for c in cmds:
        x = np.asarray(c["x"]) * c["scale"]
        cmd = InterfaceCommand(kind=c["kind"], frame=c["frame"], ee_position=x[:3],
                               ee_linear_velocity=x[3:6], ee_angular_velocity=x[6:9],
                               joint_position=x + state.theta, joint_velocity=x)
        for k in range(15):
            mount = rot("x", c["tilt"] * k / 15) @ rot("y", 0.5 * c["tilt"])
            state = JointState(state.t, state.theta, state.dtheta, mount=mount)
            out, info = ctrl3.step(state, cmd)
            assert info.status == "ok", info.message
            tol = 1e-6
            assert np.all(out.theta_d >= lo - tol) and np.all(out.theta_d <= hi + tol)
            assert np.all(np.abs(out.dtheta_d) <= vmax + tol)
            if "acceleration_limits_relaxed" not in info.active_constraints:
                assert np.all(np.abs(out.dtheta_d - prev) <= amax * DT + tol)
            for i, s in enumerate(specs):
                g = hinge_constraints(tuple(out.theta_d[3 * i:3 * i + 3, None]), s)
                assert min(float(v[0]) for v in g) > -1e-6
            prev = out.dtheta_d
            state = JointState(state.t + DT, out.theta_d, out.dtheta_d)


def test_collision_pair_never_closer_than_safety_distance():
    pair = {"body_a": "plate1", "body_b": "plate3", "interaction_distance": 0.07,
            "safety_distance": 0.04}
    target = np.radians([6, 6, 84, 84, 6, 6, 84, 6, 6])  # folds plate 3 onto plate 1
    dmin = {}
    for enabled in (True, False):
        arm = ArmModel(placement="back", modules=["strong"] * 3)
        d = default_controller_config(arm, "autonomous", {}).model_dump()
        d["solver"]["jit"] = False
        d["constraints"]["self_collision"].update(enabled=enabled, pairs=[pair])
        cfg = ControllerConfig.model_validate(d)
        ctrl = QPController(cfg)
        geom = SelfCollisionModel.from_config(cfg.constraints.self_collision, cfg.arm.specs())
        s0 = JointState(0.0, np.full(9, math.radians(45)), np.zeros(9))
        ctrl.reset(s0)
        cmd = InterfaceCommand(kind="joint_position", joint_position=target)
        state, active = s0, set()
        dist = []
        for _ in range(700):
            out, info = ctrl.step(state, cmd)
            assert info.status == "ok"
            active.update(a for a in info.active_constraints if a.startswith("collision"))
            state = JointState(state.t + DT, out.theta_d, out.dtheta_d)
            dist.append(geom.distances(state.theta)[0])
        dmin[enabled] = min(dist)
        if enabled:
            assert active == {"collision:plate1/plate3"}
    assert dmin[False] < 0.035             # the scripted approach would collide
    assert dmin[True] >= 0.04 - 1e-6       # the damper stops it at the safety distance


def test_default_pairs_and_broad_phase_bound_coal_distance():
    specs = make(["strong"] * 4).config.arm.specs()
    geom = SelfCollisionModel.from_config(
        make(["strong"] * 4).config.constraints.self_collision, specs)
    assert len(geom.pairs) == 6 + 4 * 6 * 3   # non-adjacent plates + leg panels x other plates
    rng = np.random.default_rng(3)
    for _ in range(30):
        th = rng.uniform(math.radians(5), math.radians(85), 12)
        d = geom.distances(th)
        assert np.all(geom.lower_bounds <= d + 1e-9)


def test_reconfigure_adds_and_removes_a_module_in_process():
    ctrl = make(["strong", "strong"])
    assert len(ctrl.contacts) == 1
    for modules in (["strong", "strong", "lightweight"], ["strong", "strong"]):
        ctrl.reconfigure(modules)
        n3 = 3 * len(modules)
        assert ctrl.n_motors == n3 and len(ctrl.contacts) == len(modules) - 1
        specs = ctrl.config.arm.specs()
        goal = np.radians(np.linspace(35, 55, n3))
        target = arm_transforms(goal.reshape(-1, 3), specs)[-1][:3, 3]
        s0 = JointState(0.0, np.full(n3, math.radians(45)), np.zeros(n3))
        ctrl.reset(s0)
        _, infos = run(ctrl, s0, lambda t: InterfaceCommand(kind="ee_pose", ee_position=target),
                       400)
        assert {i.status for i in infos} == {"ok"}
        assert infos[-1].task_errors["ee_position"] < 1e-4
    # the two-module problem came from the cache
    assert len(ctrl._cache) == 2
    with pytest.raises(SrlplanInputError):
        ctrl.reconfigure(["strong", "no-such-module"])
    assert ctrl.n_motors == 6


def test_failures_and_nan_give_a_hold_never_an_exception():
    ctrl = make(["strong", "strong"])
    s0 = JointState(0.0, np.full(6, 0.7), np.zeros(6))
    ctrl.reset(s0)
    out, info = ctrl.step(s0, InterfaceCommand(kind="joint_velocity", joint_velocity=np.ones(6)))
    assert info.status == "ok" and np.any(out.dtheta_d != 0)
    bad = JointState(0.005, np.full(6, np.nan), np.zeros(6))
    hold, info = ctrl.step(bad, InterfaceCommand(kind="hold"))
    assert info.status == "nan" and np.all(hold.dtheta_d == 0)
    assert np.allclose(hold.theta_d, out.theta_d)   # holds the last command
    hold, info = ctrl.step(s0, InterfaceCommand(kind="ee_pose"))  # no position
    assert info.status == "failed" and "ee_position" in info.message
    assert np.all(hold.dtheta_d == 0)
    hold, info = ctrl.step(s0, InterfaceCommand(kind="ee_pose", ee_position=[np.inf, 0, 0]))
    assert info.status == "failed" and np.all(np.isfinite(hold.theta_d))
    # a solver that gives up (OSQP with one iteration, on a state that overshot its lower
    # limit so that standing still is not feasible) is caught by the feasibility check
    weak = make(["strong", "strong"], plugin="osqp", options={"osqp": {"max_iter": 1}})
    low = JointState(0.0, np.full(6, math.radians(3.0)), np.zeros(6))
    weak.reset(low)
    hold, info = weak.step(low, InterfaceCommand(kind="hold"))
    assert info.status == "failed" and "violates" in info.message
    lo, hi, _, _ = joint_limit_arrays(weak.config)
    assert np.all(hold.dtheta_d == 0) and np.allclose(hold.theta_d, lo)  # clipped hold
    with pytest.raises(ValueError):
        ctrl.step(JointState(0, np.zeros(9), np.zeros(9)), InterfaceCommand())


def test_plugins_and_compiled_path_agree(ctrl3):
    s0 = JointState(0.0, np.radians([40, 50, 45, 45, 42, 48, 45, 45, 45]), np.zeros(9))
    ctrl3.reset(s0)
    target = ctrl3.ee_pose(s0)[:3, 3] + [0.01, -0.01, 0.005]
    cmd = InterfaceCommand(kind="ee_pose", ee_position=target)
    ref, _ = ctrl3.step(s0, cmd)
    for plugin in QP_PLUGINS:
        c = make(["strong", "strong", "lightweight"], plugin=plugin)
        c.reset(s0)
        out, info = c.step(s0, cmd)
        assert info.status == "ok", plugin
        assert np.allclose(out.dtheta_d, ref.dtheta_d, atol=1e-4), plugin


def test_casadi_jacobians_match_finite_differences_of_numpy_kinematics(ctrl3):
    """The QP's end-effector Jacobian (CasADi AD of the closed form) against numpy FK."""
    import casadi as ca

    from srlplan.modules.kinematics import arm_transform_casadi

    specs = ctrl3.config.arm.specs()
    th = ca.SX.sym("t", 9)
    T = arm_transform_casadi(th, specs)
    J = ca.Function("J", [th], [ca.jacobian(T[:3, 3], th)])
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = rng.uniform(math.radians(10), math.radians(80), 9)
        Jn = np.zeros((3, 9))
        for k in range(9):
            e = np.zeros(9)
            e[k] = 1e-6
            Jn[:, k] = (arm_transforms((q + e).reshape(3, 3), specs)[-1][:3, 3]
                        - arm_transforms((q - e).reshape(3, 3), specs)[-1][:3, 3]) / 2e-6
        assert np.allclose(np.asarray(J(q)), Jn, atol=1e-7)
    # the controller's velocity command realises the requested tip velocity
    s0 = JointState(0.0, np.radians([40, 50, 45, 45, 42, 48, 45, 45, 45]), np.zeros(9))
    ctrl3.reset(s0)
    v = np.array([0.0, 0.0, 0.01])
    state = s0
    for _ in range(80):  # let the acceleration limit ramp up
        out, info = ctrl3.step(state, InterfaceCommand(kind="ee_velocity", ee_linear_velocity=v))
        state = JointState(state.t + DT, out.theta_d, out.dtheta_d)
    Jq = np.asarray(J(state.theta))
    assert np.allclose(Jq @ out.dtheta_d, v, atol=2e-4)


def test_tighter_fold_limit_becomes_rows_and_binds():
    arm = ArmModel(placement="back", modules=["strong", "strong"])
    d = default_controller_config(arm, "autonomous", {}).model_dump()
    d["solver"]["jit"] = False
    default = QPController(ControllerConfig.model_validate(d))
    assert default._problem.n_rows == default._problem.k_coll  # box implies every hinge row
    d["constraints"]["hinge_limits"]["min_deg"] = 40.0
    ctrl = QPController(ControllerConfig.model_validate(d))
    assert ctrl._problem.row_names == [f"hinge_fold:m{i}.leg{j}" for i in range(2)
                                       for j in range(3)]
    from srlplan.modules.legs import hinge_angles

    s0 = JointState(0.0, np.full(6, math.radians(45)), np.zeros(6))
    ctrl.reset(s0)
    cmd = InterfaceCommand(kind="joint_position", joint_position=np.full(6, math.radians(6)))
    state, infos = run(ctrl, s0, lambda t: cmd, 400)
    folds = [np.degrees(np.asarray(hinge_angles(tuple(state.theta[3 * i:3 * i + 3, None]),
                                                s).mid)) for i, s in
             enumerate(ctrl.config.arm.specs())]
    assert min(float(f.min()) for f in folds) >= 40.0 - 1e-3
    assert min(float(f.min()) for f in folds) < 40.5          # it went to the limit
    assert any(a.startswith("hinge_fold") for a in infos[-1].active_constraints)


def test_trajectory_task_tracks_stirring_circle_with_feed_forward():
    ctrl = make(["strong", "strong", "strong"], hints={"activity": "stir"})
    path = ctrl.config.tasks.trajectory.path
    assert ctrl.config.tasks.trajectory.enabled and path.frame == "base"
    s0 = JointState(0.0, np.full(9, math.radians(45)), np.zeros(9))
    errs = {}
    for ff in (True, False):
        ctrl.reset(s0)

        def cmd_at(t, ff=ff):
            p, v = path.sample(t)
            return InterfaceCommand(kind="ee_pose", ee_position=p,
                                    ee_linear_velocity=v if ff else None)

        state, infos = run(ctrl, s0, cmd_at, 1600)  # 8 s: two turns
        assert {i.status for i in infos} == {"ok"}
        errs[ff] = max(i.task_errors["ee_position"] for i in infos[800:])
    assert errs[True] < 1e-3            # sub-millimetre on the second turn
    assert errs[True] < 0.5 * errs[False]  # the feed-forward is what makes it so


def test_dim_weight_frees_an_axis():
    """position_dim_weight (0, 1, 1): x is left free, y and z are driven to the target."""
    arm = ArmModel(placement="back", modules=["strong", "strong"])
    d = default_controller_config(arm, "autonomous", {}).model_dump()
    d["solver"]["jit"] = False
    d["tasks"]["end_effector"]["position_dim_weight"] = (0.0, 1.0, 1.0)
    ctrl = QPController(ControllerConfig.model_validate(d))
    s0 = JointState(0.0, np.full(6, math.radians(45)), np.zeros(6))
    ctrl.reset(s0)
    p0 = ctrl.ee_pose(s0)[:3, 3]
    target = p0 + [0.03, 0.01, -0.01]
    state, infos = run(ctrl, s0, lambda t: InterfaceCommand(kind="ee_pose", ee_position=target),
                       600)
    p = ctrl.ee_pose(state)[:3, 3]
    assert np.allclose(p[1:], target[1:], atol=1e-4)
    assert abs(p[0] - target[0]) > 0.02        # x did not follow
    assert infos[-1].task_errors["ee_position"] < 1e-4  # the error is the masked one


def test_infeasible_with_acceleration_bounds_is_resolved_without_them(ctrl3):
    """Folding toward the base at full speed: collision dampers switch on, the QP with the
    acceleration bounds becomes infeasible; the relaxed QP still respects every other limit."""
    lo, hi, vmax, _ = joint_limit_arrays(ctrl3.config)
    geom = ctrl3.collision_model
    start = np.clip([1.0, 1.0, 0.5, 1.0, 0.125, 0.1015625, 1.0, 1.0, 1.0], lo, hi)
    state = JointState(0.0, start, np.zeros(9))
    ctrl3.reset(state)
    relaxed = 0
    for _ in range(80):
        out, info = ctrl3.step(state, InterfaceCommand(kind="ee_pose", ee_position=np.zeros(3)))
        assert info.status == "ok"
        relaxed += "acceleration_limits_relaxed" in info.active_constraints
        assert np.all(out.theta_d >= lo - 1e-9) and np.all(out.theta_d <= hi + 1e-9)
        assert np.all(np.abs(out.dtheta_d) <= vmax + 1e-9)
        state = JointState(state.t + DT, out.theta_d, out.dtheta_d)
        assert geom.distances(state.theta).min() >= geom.safety.min() - 1e-4
    assert relaxed >= 1


def test_an_unwritable_qp_cache_still_compiles(tmp_path, monkeypatch):
    """$SRLPLAN_CACHE_DIR not writable: the library is kept for this process, not an error."""
    import casadi as ca

    from srlplan.control.codegen import compiled

    blocker = tmp_path / "cache"
    blocker.write_text("a file, not a folder")
    monkeypatch.setenv("SRLPLAN_CACHE_DIR", str(blocker))
    x = ca.SX.sym("x")
    f = compiled(ca.Function(f"cache_probe_{tmp_path.name[-8:]}", [x], [3 * x]))
    assert float(f(2.0)) == 6.0


def _independent_tick(cfg, theta, theta_post, dtheta_prev, target):
    """The tick's QP rebuilt from the maths of docs/control.md with nothing of the
    controller: finite-difference Jacobians of the numpy kinematics, the joint boxes
    written out, solved as a bounded least-squares problem by scipy (lsq_linear).
    Tasks: posture (active + passive), end-effector position, damping; limits: position
    (braking distance), velocity, acceleration. Hinge rows (implied) and collisions off."""
    from scipy.optimize import lsq_linear

    from srlplan.modules.legs import hinge_angles

    specs = cfg.arm.specs()
    n3 = theta.size
    ee, post, reg = cfg.tasks.end_effector, cfg.tasks.posture, cfg.tasks.regularisation

    def tip(q):
        return arm_transforms(q.reshape(-1, 3), specs)[-1][:3, 3]

    def folds(q):
        return np.concatenate([np.asarray(hinge_angles(tuple(q[3 * i:3 * i + 3, None]), s).mid)
                               [:, 0] for i, s in enumerate(specs)])

    def jac(f, q, h=1e-7):
        return np.stack([(f(q + h * e) - f(q - h * e)) / (2 * h) for e in np.eye(n3)], axis=1)

    rows = [np.sqrt(ee.position_weight) * jac(tip, theta),
            np.sqrt(post.weight) * np.eye(n3),
            np.sqrt(post.weight * post.passive_weight) * jac(folds, theta),
            np.sqrt(reg) * np.eye(n3)]
    rhs = [np.sqrt(ee.position_weight) * ee.position_stiffness * (target - tip(theta)),
           np.sqrt(post.weight) * post.stiffness * (theta_post - theta),
           np.sqrt(post.weight * post.passive_weight) * post.stiffness
           * (folds(theta_post) - folds(theta)),
           np.zeros(n3)]
    lo, hi, vmax, amax = joint_limit_arrays(cfg)
    dt = cfg.solver.dt

    def brake(d):
        return -amax * dt + np.sqrt((amax * dt) ** 2 + 2 * amax * np.maximum(d, 0))

    lower = np.maximum.reduce([-brake(theta - lo), -vmax, dtheta_prev - amax * dt])
    upper = np.minimum.reduce([brake(hi - theta), vmax, dtheta_prev + amax * dt])
    sol = lsq_linear(np.vstack(rows), np.concatenate(rhs), bounds=(lower, upper),
                     method="bvls", tol=1e-14)
    return sol.x, lower, upper


@pytest.mark.parametrize("plugin", ["daqp", "qpoases"])  # active-set: exact optima
def test_tick_equals_an_independent_solve_of_the_same_problem(plugin):
    """The controller's dtheta against scipy on the QP built from the numpy kinematics,
    at ticks where the acceleration box binds (the start), where the velocity box binds
    (full speed toward a far target) and where nothing binds (converging)."""
    arm = ArmModel(placement="back", modules=["strong", "lightweight"])
    d = default_controller_config(arm, "autonomous", {}).model_dump()
    d["solver"].update(jit=False, plugin=plugin)
    d["constraints"]["self_collision"]["enabled"] = False
    d["constraints"]["joint_limits"]["velocity_scale"] = 0.25  # so that the speed limit binds
    cfg = ControllerConfig.model_validate(d)
    ctrl = QPController(cfg)
    theta0 = np.radians([40, 50, 45, 45, 42, 48])
    s0 = JointState(0.0, theta0, np.zeros(6))
    ctrl.reset(s0)
    far = ctrl.ee_pose(JointState(0, np.radians([20, 70, 60, 30, 70, 25]), np.zeros(6)))[:3, 3]
    state, prev = s0, np.zeros(6)
    kinds = set()
    for k in range(160):
        cmd = InterfaceCommand(kind="ee_pose", ee_position=far)
        out, info = ctrl.step(state, cmd)
        assert info.status == "ok"
        if k in (0, 1, 12, 20, 40, 80, 159):
            ref, lower, upper = _independent_tick(cfg, state.theta, theta0, prev, far)
            assert np.allclose(out.dtheta_d, ref, atol=2e-5 * max(1.0, np.abs(ref).max())), k
            kinds.update(a.split(":")[0] for a in info.active_constraints)
            # and the tick is what it says: theta_d = theta + dt dtheta
            assert np.allclose(out.theta_d, state.theta + DT * out.dtheta_d, atol=1e-15)
        prev = out.dtheta_d
        state = JointState(state.t + DT, out.theta_d, out.dtheta_d)
    assert {"acceleration_limit", "velocity_limit"} <= kinds
