"""Test-session set-up shared by every area.

* ``SRLPLAN_CACHE_DIR`` points at one temporary folder for the whole session, so the
  tests never read or write the user's cache, and workspaces computed by one test are
  reused by the next (as they would be for a user).
* Matplotlib draws off-screen.
* ``@pytest.mark.needs_plugin("srlplan-parametric-body")``: the test runs an example plugin
  from ``plugins/``; when that package is not installed the test fails with the one pip
  command that installs it (the README's install command installs both).
"""

import os
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(autouse=True, scope="session")
def _session_cache_dir(tmp_path_factory):
    old = os.environ.get("SRLPLAN_CACHE_DIR")
    os.environ["SRLPLAN_CACHE_DIR"] = str(tmp_path_factory.mktemp("srlplan-cache"))
    yield
    if old is None:
        os.environ.pop("SRLPLAN_CACHE_DIR", None)
    else:
        os.environ["SRLPLAN_CACHE_DIR"] = old


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "needs_plugin(dist, ...): runs the example plugin(s) in plugins/DIST; fails "
        "with the pip command that installs a missing one")


@pytest.fixture(autouse=True)
def _needs_plugin(request):
    """Fail a ``needs_plugin`` test up front, naming the package and how to install it."""
    missing = []
    for mark in request.node.iter_markers("needs_plugin"):
        for dist in mark.args:
            try:
                distribution(dist)
            except PackageNotFoundError:
                missing.append(dist)
    if missing:
        folders = " ".join(f"-e plugins/{d}" for d in missing)
        pytest.fail(f"this test needs the example plugin package(s) {', '.join(missing)}, which "
                    f"are not installed; install them with `pip install {folders}` from {ROOT} "
                    "(the README's install command installs them)", pytrace=False)
