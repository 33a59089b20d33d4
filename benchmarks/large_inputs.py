"""Hostile and huge task files through `srlplan solve --json` (issue 9 item 4): wall time,
peak memory (max RSS of the child process) and exit code of each case.

    python benchmarks/large_inputs.py [--keep DIR]

Cases (files generated into a temporary folder):
  alias-bomb       716-byte 'billion laughs' in the name field       -> exit 2 (< 1 s)
  points-1.2M      1.2 M points, 47 MiB of YAML                      -> exit 2 (size limit)
  points-100k      100,000 points (MAX_POINTS), ~4 MiB               -> solved
  mesh-20k         a 20,480-face mesh region                         -> solved
  mesh-80k         an 81,920-face mesh region                        -> solved
The workspace cache is warmed first (one solve of the cup position), so the figures are
the input handling, not the workspace engine's first computation.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

CUP = [0.40, 0.0, 1.30]


def _task(region: dict) -> dict:
    return {"srlplan": 1, "name": "large", "regions": [region],
            "constraints": {"placements": ["chest", "back"], "inventory": {"strong": 2}}}


def _points_file(path: Path, n: int) -> None:
    pts = np.array(CUP) + np.random.default_rng(0).uniform(-0.02, 0.02, (n, 3))
    head = ("srlplan: 1\nname: cloud\nconstraints: {placements: [chest, back], "
            "inventory: {strong: 2}}\nregions:\n  - name: cloud\n    kind: non-collaborative\n"
            "    shape:\n      type: points\n      points_m:\n")
    with path.open("w") as fh:
        fh.write(head)
        fh.writelines(f"        - [{x:.6f}, {y:.6f}, {z:.6f}]\n" for x, y, z in pts)


def _bomb(path: Path) -> None:
    lines = ["srlplan: 1", "a0: &a0 [" + ", ".join(["lol"] * 9) + "]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 10)]
    path.write_text("\n".join(lines + ["name: *a9", "regions: []"]) + "\n")


def _mesh(path: Path, subdivisions: int) -> int:
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.03)
    ball.export(path.with_suffix(".stl"))
    path.write_text(yaml.safe_dump(_task({"name": "ball", "kind": "non-collaborative",
                                          "shape": {"type": "mesh",
                                                    "file": path.with_suffix(".stl").name,
                                                    "xyz_m": CUP}})))
    return len(ball.faces)


def run(path: Path) -> tuple[float, float, float, int, str]:
    """(wall s, CPU s, max RSS MiB, exit code, first line of stderr) of
    `srlplan solve --json` (CPU = user + system time of the child: steadier than the wall
    time on a shared machine)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "srlplan", "solve", str(path), "--json"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    err = proc.stderr.read().decode(errors="replace").strip().splitlines()
    proc.stderr.close()
    return (wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024,
            os.waitstatus_to_exitcode(status), err[0] if err else "")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--keep", type=Path, help="write the files here and keep them")
    args = ap.parse_args()
    tmp = args.keep or Path(tempfile.mkdtemp(prefix="srlplan-large-"))
    tmp.mkdir(parents=True, exist_ok=True)
    warm = tmp / "warm.yaml"
    warm.write_text(yaml.safe_dump(_task({"name": "cup", "kind": "non-collaborative", "shape": {
        "type": "sphere", "center_m": CUP, "radius_m": 0.02}})))
    run(warm)
    cases = []
    _bomb(tmp / "bomb.yaml")
    cases.append(("alias-bomb", tmp / "bomb.yaml", f"{(tmp / 'bomb.yaml').stat().st_size} B"))
    _points_file(tmp / "points_1200k.yaml", 1_200_000)
    cases.append(("points-1.2M", tmp / "points_1200k.yaml",
                  f"{(tmp / 'points_1200k.yaml').stat().st_size / 2**20:.1f} MiB"))
    _points_file(tmp / "points_100k.yaml", 100_000)
    cases.append(("points-100k", tmp / "points_100k.yaml",
                  f"{(tmp / 'points_100k.yaml').stat().st_size / 2**20:.1f} MiB"))
    for sub, label in ((5, "mesh-20k"), (6, "mesh-80k")):
        faces = _mesh(tmp / f"{label}.yaml", sub)
        cases.append((label, tmp / f"{label}.yaml", f"{faces:,} faces"))
    print(f"{'case':<13} {'input':>14} {'wall s':>7} {'CPU s':>6} {'max RSS MiB':>12} "
          f"{'exit':>5}  message")
    for label, path, size in cases:
        wall, cpu, rss, rc, err = run(path)
        print(f"{label:<13} {size:>14} {wall:7.2f} {cpu:6.2f} {rss:12.0f} {rc:5d}  {err[:70]}")
    # the same checks in-process, without the interpreter's start and imports
    import srlplan.io as sio
    from srlplan.errors import SrlplanInputError

    for label, name in (("alias-bomb", "bomb.yaml"), ("points-1.2M", "points_1200k.yaml")):
        t0 = time.perf_counter()
        try:
            sio.read_yaml(tmp / name)
        except SrlplanInputError:
            pass
        print(f"{label}: rejected by srlplan.io.read_yaml in "
              f"{1e3 * (time.perf_counter() - t0):.1f} ms")
    empty = tmp / "empty.yaml"
    empty.write_text("srlplan: 1\n")
    wall, cpu, rss, rc, _ = run(empty)
    print(f"interpreter start + imports + an immediate exit 2: {wall:.2f} s wall, {cpu:.2f} CPU s")


if __name__ == "__main__":
    main()
