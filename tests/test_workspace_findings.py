"""The paper's findings (Results "Reconfiguration Strategy", "Adaptable Control
Strategy"; Fig. 2C), each a test on the volumetric method at its default
resolution (the converged method; the paper method is checked where it agrees).

Tolerances: where the paper says 1.0 we accept >= 0.98 (our error estimate is a
few per cent of |R| at small n). Where our model does not reproduce a finding
exactly the test asserts what we find and docs/fidelity.md says why.
"""

from __future__ import annotations

import numpy as np
import pytest

from srlplan.body import load_body
from srlplan.workspace import analyze, workspace_set

PLACEMENTS = ["chest", "back", "leg-front", "leg-side"]


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SRLPLAN_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "srlplan-cache"))
        yield analyze(load_body("average"), PLACEMENTS, range(1, 11))


def w(table, p, n, key):
    return table.row(p, n)[key]


def test_volumes_obey_the_set_algebra_of_eq2_everywhere(table):
    """Eq. 2 on every row's volumes: C, E_V and E_NV (each counted through its own mask)
    partition R, |C| + |E_V| + |E_NV| = |R|; A = R u H with C = R n H, so
    |A| = |H| + |R| - |C|, C lies inside both R and H and A contains both; the body-aware
    R lies inside the free arm's R_free.

    C is counted on the finer of R's and H's grids (srlplan.workspace.volumetric.
    classify_volumes), so the inclusions hold exactly on every row. (Counted on R's grid,
    chest n = 10 had |C| = 1.015 > |H| = 1.005 m^3 and so |A| < |R|.)"""
    for r in table.rows:
        v = r["volumes"]
        assert min(v.values()) >= 0.0
        assert v["C"] + v["E_V"] + v["E_NV"] == pytest.approx(v["R"], rel=1e-9)
        assert v["A"] == pytest.approx(v["H"] + v["R"] - v["C"], rel=1e-9)
        assert v["C"] <= v["R"] * (1 + 1e-9)
        assert v["C"] <= v["H"] * (1 + 1e-9)
        assert v["A"] >= v["H"] * (1 - 1e-9)
        assert v["A"] >= v["R"] * (1 - 1e-9)
        assert v["R"] <= v["R_free"] * (1 + 1e-9)
        assert r["r_e"] >= r["r_ev"] - 1e-9 >= 1.0 - 1e-6


def test_chest(table):
    """Chest (p1): w_C = 1.0 for small n; for n > 4, E_V appears and grows while w_C falls.
    Deviation: n = 1, 3, 4 give w_C ~0.98, 0.95 and 0.89, not 1.0 (the hands cannot
    reach the pocket within ~0.3 m of their own shoulder in front of the sternum; a
    convex hull of H fills it; docs/fidelity.md). n = 2 (the cup scenario) is 1.0."""
    assert w(table, "chest", 2, "w_C") >= 0.98
    assert w(table, "chest", 1, "w_C") >= 0.95
    for n in (3, 4):
        assert w(table, "chest", n, "w_C") >= 0.85
    wc = [w(table, "chest", n, "w_C") for n in range(4, 11)]
    assert all(a > b for a, b in zip(wc, wc[1:]))
    for n in range(5, 11):
        assert w(table, "chest", n, "w_EV") > w(table, "chest", 4, "w_EV") + 0.05


def test_back(table):
    """Back (p2): w_ENV = 1.0 for small n, C appears for large n. Deviation: C appears
    one module earlier than in the paper (w_C ~ 0.05 at n = 6, with the wearer's body
    excluded; 0.06 body-blind): six modules can curl over the shoulder into H
    (docs/fidelity.md)."""
    for n in range(1, 6):
        assert w(table, "back", n, "w_ENV") >= 0.98
    assert w(table, "back", 6, "w_ENV") >= 0.9
    for n in range(7, 11):
        assert w(table, "back", n, "w_C") > 0.05


def test_front_of_leg(table):
    """Front of the leg (p3): R = C u E_V (w_ENV ~ 0) for the short arms the paper uses
    there (n <= 4). Deviation: for n >= 5 the arm reaches behind the eyes' coronal plane
    and E_NV grows (docs/fidelity.md)."""
    for n in range(1, 5):
        assert w(table, "leg-front", n, "w_ENV") <= 0.01
        assert w(table, "leg-front", n, "w_C") + w(table, "leg-front", n, "w_EV") >= 0.99


def test_side_of_leg(table):
    """Side of the leg (p4): C, E_V and E_NV are all present."""
    for n in range(3, 11):
        for key in ("w_C", "w_EV", "w_ENV"):
            assert w(table, "leg-side", n, key) > 0.01


def test_scenarios(table):
    """Scenarios: chest n=2 w_C = 1.0; front of the leg n=3 w_C = 0.21, w_EV = 0.79
    (+-0.05: our error estimate at n = 3); back n=2 w_ENV = 1.0."""
    assert w(table, "chest", 2, "w_C") >= 0.98
    assert w(table, "leg-front", 3, "w_C") == pytest.approx(0.21, abs=0.05)
    assert w(table, "leg-front", 3, "w_EV") == pytest.approx(0.79, abs=0.05)
    assert w(table, "back", 2, "w_ENV") >= 0.98


def test_scenarios_paper_method_chest_and_back(tmp_path, monkeypatch):
    """The paper method agrees on the chest and back scenarios (R is far inside or far
    outside H, so the k-d tree threshold does not matter); it does not on the front of
    the leg (w_C ~ 0.01: with 10^4 samples almost no R point is within the threshold of
    an H sample; docs/fidelity.md)."""
    monkeypatch.setenv("SRLPLAN_CACHE_DIR", str(tmp_path))
    body = load_body("average")
    assert workspace_set(body, "chest", ("strong",) * 2, "paper").ratios["w_C"] >= 0.98
    assert workspace_set(body, "back", ("strong",) * 2, "paper").ratios["w_ENV"] >= 0.98
    ws = workspace_set(body, "leg-front", ("strong",) * 3, "paper")
    v = ws.volumes   # convex hulls: the parts rebuild R within the paper's 10 % (Methods)
    assert abs(v["C"] + v["E_V"] + v["E_NV"] - v["R"]) <= 0.10 * v["R"]
    assert v["A"] == pytest.approx(v["H"] + v["R"] - v["C"], rel=1e-9)
    assert v["A"] >= max(v["H"], v["R"]) * (1 - 1e-9)
    assert ws.threshold is not None and ws.threshold > 0
    assert np.isfinite(ws.volumes["H"]) and ws.volumes["H"] > 0
