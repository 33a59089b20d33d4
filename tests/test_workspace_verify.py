"""The independent workspace verifier (srlplan/workspace/verify.py, issue 14 items 1 and 5).

A synthetic chain whose reachable set is known exactly (a spherical shell: an enclosed
cavity and a maximum reach) checks that the verifier finds the void and the reach and
detects deliberately wrong grids; the module stack checks the engine against it.
"""

from __future__ import annotations

import numpy as np
import pytest

from srlplan.workspace.verify import Chain, VerifyParams, reference_set, robot_chain, solve_ik


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    # shared with the other workspace tests: a warm cache of the engine's grids
    monkeypatch.setenv("SRLPLAN_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "srlplan-cache"))

R_IN, R_OUT = 0.3, 0.5
SHELL = 4.0 / 3.0 * np.pi * (R_OUT ** 3 - R_IN ** 3)
PITCH = 0.02
FAST = VerifyParams(samples=2500, calibration=400, probes=48, pool=20000, rounds=2,
                    confidence=0.99)


def shell_chain() -> Chain:
    """x = (r, azimuth, elevation) -> r (cos e cos a, cos e sin a, sin e): the reachable set
    is exactly the shell R_IN <= |p| <= R_OUT (cavity |p| < R_IN, maximum reach R_OUT)."""
    lo = np.array([R_IN, -np.pi, -np.pi / 2])
    hi = np.array([R_OUT, np.pi, np.pi / 2])

    def position(x):
        r, a, e = x[:, 0], x[:, 1], x[:, 2]
        return np.stack([r * np.cos(e) * np.cos(a), r * np.cos(e) * np.sin(a), r * np.sin(e)],
                        axis=1)

    return Chain(position, lo, hi)


def shell_grid(fill: bool = False, dilate: int = 0):
    """The shell voxelised by the centre rule; optionally with the cavity filled or the set
    dilated by whole voxels (the wrong grids an engine could produce)."""
    from scipy import ndimage

    n = int(np.ceil(2 * (R_OUT + 0.1) / PITCH))
    origin = np.full(3, -n * PITCH / 2)
    c = (np.indices((n, n, n)).reshape(3, -1).T + 0.5) * PITCH + origin
    r = np.linalg.norm(c, axis=1).reshape(n, n, n)
    g = (r >= R_IN) & (r <= R_OUT)
    if fill:
        g = ndimage.binary_fill_holes(g)
    if dilate:
        g = ndimage.binary_dilation(g, iterations=dilate)
    return origin, PITCH, g


@pytest.fixture(scope="module")
def exact_ref():
    o, p, g = shell_grid()
    return reference_set([shell_chain()], o, p, g, FAST, (7,)), g


def test_verifier_interval_contains_the_exact_shell_volume(exact_ref):
    ref, g = exact_ref
    assert ref.lo <= SHELL <= ref.hi
    assert (ref.hi - ref.lo) / SHELL < 0.05
    assert ref.miss_rate < 0.01  # calibration: the IK reaches known tips


def test_verifier_finds_the_maximum_reach(exact_ref):
    ref, _ = exact_ref
    pr = ref.sample.probes
    assert np.isfinite(pr.reach).mean() > 0.95
    tip = pr.centre + pr.directions * pr.reach[:, None]      # the outermost reached point
    err = np.abs(np.linalg.norm(tip, axis=1) - R_OUT)
    assert np.nanmedian(err) < 1e-3 and np.nanmax(err) < 5e-3
    assert np.nanmedian(np.abs(pr.drift)) < PITCH          # the right grid: no drift


def test_filled_cavity_is_detected():
    o, p, g = shell_grid(fill=True)
    ref = reference_set([shell_chain()], o, p, g, FAST, (8,))
    engine = np.count_nonzero(g) * p ** 3
    # the reference still finds the void: its interval holds the shell, not the ball
    assert ref.lo <= SHELL <= ref.hi
    assert engine / ref.hi - 1 > 0.2      # the filled grid is > 20 % too big, surely


def test_dilated_grid_is_detected_with_its_outward_drift():
    o, p, g = shell_grid(dilate=1)
    ref = reference_set([shell_chain()], o, p, g, FAST, (9,))
    engine = np.count_nonzero(g) * p ** 3
    assert ref.lo <= SHELL <= ref.hi
    assert engine / ref.hi - 1 > 0.1
    drift = ref.sample.probes.drift
    assert 0.5 * PITCH < np.nanmedian(drift) < 2.0 * PITCH


def test_eroded_grid_under_reach_is_found_beyond_it():
    """A grid two voxels too small: the true set extends into the outer layers, which the
    verifier samples, so the reference is still the shell."""
    from scipy import ndimage

    o, p, g = shell_grid()
    g = ndimage.binary_erosion(g, iterations=2)
    ref = reference_set([shell_chain()], o, p, g, FAST, (10,))
    assert ref.lo <= SHELL <= ref.hi


def test_robot_jacobian_matches_forward_kinematics():
    from srlplan.modules.kinematics import arm_transforms
    from srlplan.modules.types import STRONG

    ch = robot_chain([STRONG] * 3)
    x = ch.sample(np.random.default_rng(0), 200)
    p, J = ch.position_and_jacobian(x)
    assert np.allclose(p, arm_transforms(x.reshape(-1, 3, 3), [STRONG] * 3)[:, -1, :3, 3])
    h = 1e-6
    for j in (0, 4, 8):
        xp = x.copy()
        xp[:, j] += h
        assert np.allclose((ch.position(xp) - p) / h, J[..., j], atol=1e-5)


def test_ik_reaches_tips_and_rejects_far_points():
    from srlplan.modules.types import STRONG

    ch = robot_chain([STRONG] * 2)
    rng = np.random.default_rng(1)
    x = ch.sample(rng, 300)
    tips = ch.position(x)
    start = np.clip(x + rng.normal(0, 0.05, x.shape), ch.lo, ch.hi)
    found, res, xs = solve_ik(ch, tips, start)
    assert found.mean() > 0.95
    assert np.allclose(ch.position(xs[found]), tips[found], atol=2e-6)
    far, _, _ = solve_ik(ch, tips * 3.0, start)
    assert not far.any()


TOL_R = 0.03
"""Engine vs verifier on R_1..R_3. R_1 is exact in the engine (closed form), so it must
lie in the verifier's interval widened by the centre rule's voxel error (0.5 %). For
n = 2, 3 issue 14 measured the engine 1.5-2 % low; this bound is 3 % until the engine
meets the 1 % target (then lower it)."""


@pytest.mark.parametrize("n", [1, 2, 3])
def test_engine_R_against_verifier(n):
    from srlplan.modules.types import STRONG
    from srlplan.workspace.volumetric import robot_set

    R = robot_set([STRONG] * n, 64, 13)
    ref = reference_set([robot_chain([STRONG] * n)], R.origin, R.pitch, R.grid,
                        VerifyParams(samples=2000, calibration=600, probes=16, pool=30000,
                                     rounds=3),
                        (1, n))
    lo, hi = R.volume / ref.hi - 1, R.volume / ref.lo - 1
    if n == 1:
        assert lo - 0.005 <= 0 <= hi + 0.005
    assert lo < TOL_R and hi > -TOL_R


def test_verifier_is_seeded_and_deterministic():
    o, p, g = shell_grid()
    params = FAST.model_copy(update={"samples": 600, "calibration": 100, "probes": 8})
    a = reference_set([shell_chain()], o, p, g, params, (11,))
    b = reference_set([shell_chain()], o, p, g, params, (11,))
    assert (a.volume, a.lo, a.hi) == (b.volume, b.lo, b.hi)


def test_analyze_verify_json_adds_verified_error_and_keeps_every_key(capsys):
    import json

    from srlplan.cli.main import main

    # the reference knows no body: like-for-like with the paper's body-blind sets (the
    # default H leaves out the trunk, docs/fidelity.md "The wearer's body")
    argv = ["analyze", "--json", "--modules", "1", "--placements", "chest", "--body-blind"]
    assert main(argv) == 0
    base = json.loads(capsys.readouterr().out)
    assert main(argv + ["--verify", "--verify-samples", "2000"]) == 0
    out = json.loads(capsys.readouterr().out)
    row, row0 = out["rows"][0], base["rows"][0]
    assert {k: v for k, v in row.items() if k != "verified_error"} == row0
    ve = row["verified_error"]
    assert set(ve) == {"H", "R", "A", "C", "E_V", "E_NV"}
    for k, e in ve.items():
        assert e["lo"] <= e["error"] <= e["hi"]
        assert e["hi"] - e["lo"] < 0.05, k
    # R_1 is exact in the engine and H within 0.1 % (issue 14): both inside their interval
    assert ve["R"]["lo"] - 0.005 < 0 < ve["R"]["hi"] + 0.005
    assert ve["H"]["lo"] < 0.005 and ve["H"]["hi"] > -0.005
    assert out["verification"]["sets"]["R1"]["ik_miss_rate"] < 0.02


def test_verify_samples_out_of_range_is_bad_input(capsys):
    from srlplan.cli.main import main

    assert main(["analyze", "--modules", "1", "--verify", "--verify-samples", "3"]) == 2
    err = capsys.readouterr().err
    assert "--verify-samples" in err and "100..1000000" in err
