"""The volumetric method (srlplan.workspace.volumetric): its on-disk cache, what its
results depend on (module geometry, not mass), its error estimates."""

from __future__ import annotations

import pytest

from srlplan.body import load_body
from srlplan.modules.types import STRONG
from srlplan.workspace import VolumetricParams, workspace_set
from srlplan.workspace import cache

FAST = VolumetricParams(robot_resolution=24, pose_samples=5, human_pitch=0.04, human_samples=16)


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("ws-sets-cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SRLPLAN_CACHE_DIR", str(d))
        yield d


@pytest.fixture(scope="module")
def body():
    return load_body("average")


@pytest.fixture(scope="module")
def sets(body, cache_dir):
    return {p: workspace_set(body, p, ("strong",) * 4, params=FAST)
            for p in ("chest", "back", "leg-front", "leg-side")}


def test_error_estimates_are_bounded(sets):
    for ws in sets.values():
        assert 0 <= ws.rel_error < 1
        assert all(ws.errors[k] >= 0 for k in ws.errors)


def test_cache_hit_is_identical_and_writes_files(body, cache_dir, sets):
    files = list((cache_dir / "workspace").glob("*.entry"))
    assert files
    again = workspace_set(body, "chest", ("strong",) * 4, params=FAST)
    assert again.volumes == sets["chest"].volumes
    assert len(list((cache_dir / "workspace").glob("*.entry"))) == len(files)


def test_cache_key_depends_on_everything():
    base = {"geometry": [STRONG.model_dump()], "resolution": 32}
    k = cache.content_key("R", base)
    assert k == cache.content_key("R", dict(base))
    assert k != cache.content_key("R", {**base, "resolution": 33})
    assert k != cache.content_key("H", base)


def test_mixed_module_kinds_share_geometry(body, cache_dir, sets):
    """Strong and lightweight modules have the same geometry, so the same workspace."""
    mixed = workspace_set(body, "chest", ("strong", "strong", "lightweight", "lightweight"),
                          params=FAST)
    assert mixed.volumes == pytest.approx(sets["chest"].volumes)


def test_module_with_other_dimensions_changes_r(body, cache_dir):
    long_legs = STRONG.model_copy(update={"kind": "long", "link": 0.075})
    a = workspace_set(body, "chest", ("strong",), params=FAST)
    b = workspace_set(body, "chest", (long_legs,), params=FAST)
    assert b.volumes["R"] > 1.3 * a.volumes["R"]


def test_corrupt_cache_entry_is_recomputed(body, tmp_path, monkeypatch):
    monkeypatch.setenv("SRLPLAN_CACHE_DIR", str(tmp_path))
    first = workspace_set(body, "back", ("strong",) * 2, params=FAST)
    for f in (tmp_path / "workspace").glob("*.entry"):
        f.write_bytes(b"not a zip file")
    again = workspace_set(body, "back", ("strong",) * 2, params=FAST)
    assert again.volumes == pytest.approx(first.volumes)
