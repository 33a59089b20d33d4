"""Voxel sets: the common representation of H, R and their Boolean combinations.

Paper, Methods "SRL Workspace Calculation" and Eq. 2: the sets are point sets in
space; here each is an axis-aligned boolean voxel grid whose voxel is *in* the
set when its centre is (the centre rule; see docs/fidelity.md for how each set
is built so that the rule holds up to a stated error).
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np

CHUNK = 4_000_000
"""Points per vectorised block (bounds memory to ~100 MB)."""


@dataclass(frozen=True, eq=False)
class Occupancy:
    """A voxel set: ``grid[i, j, k]`` covers ``origin + pitch * ([i, j, k] + [0, 1))``.

    Attributes:
        origin: (3,) lower corner of voxel (0, 0, 0) [m].
        pitch: voxel edge [m].
        grid: boolean occupancy, shape (nx, ny, nz).
        sdf: optional signed distance to the set at the voxel centres (float32, metres,
            > 0 outside; R's levels carry it, srlplan.workspace.robot); ``grid`` is
            ``sdf <= 0`` where it is given.
    """

    origin: np.ndarray
    pitch: float
    grid: np.ndarray
    sdf: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.grid.shape)  # type: ignore[return-value]

    @property
    def count(self) -> int:
        return int(np.count_nonzero(self.grid))

    @property
    def volume(self) -> float:
        """Volume of the set [m^3]: occupied voxels times the voxel volume."""
        return self.count * self.pitch ** 3

    def index(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Voxel indices (N, 3) of ``pts`` and a mask of those inside the grid box."""
        idx = np.floor((np.asarray(pts, dtype=float) - self.origin) / self.pitch).astype(np.intp)
        inb = np.all((idx >= 0) & (idx < np.asarray(self.grid.shape)), axis=-1)
        return idx, inb

    def contains(self, pts: np.ndarray) -> np.ndarray:
        """Membership of points (N, 3) [m] in the set -> bool (N,)."""
        pts = np.asarray(pts, dtype=float)
        flat = pts.reshape(-1, 3)
        idx, inb = self.index(flat)
        out = np.zeros(flat.shape[0], dtype=bool)
        sel = idx[inb]
        out[inb] = self.grid[sel[:, 0], sel[:, 1], sel[:, 2]]
        return out.reshape(pts.shape[:-1])

    def points(self) -> np.ndarray:
        """Centres (N, 3) of the occupied voxels [m]."""
        return (np.argwhere(self.grid) + 0.5) * self.pitch + self.origin

    def boundary(self, layers: int = 1) -> np.ndarray:
        """Boolean grid of the occupied voxels within ``layers`` 6-steps of the outside."""
        from scipy import ndimage  # lazy: ~0.4 s of import a warm solve does not need

        inner = ndimage.binary_erosion(self.grid, iterations=layers, border_value=0)
        return self.grid & ~inner

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned box (lo, hi) [m] of the occupied voxels."""
        nz = np.argwhere(self.grid)
        if nz.size == 0:
            return self.origin.copy(), self.origin.copy()
        return (nz.min(0) * self.pitch + self.origin,
                (nz.max(0) + 1) * self.pitch + self.origin)

    def distance(self, pts: np.ndarray) -> np.ndarray:
        """Signed distance [m] (> 0 outside) at points (N, 3), trilinear in :attr:`sdf`
        (needs it); points outside the grid box read the value of its nearest face."""
        if self.sdf is None:
            raise ValueError("this voxel set carries no signed distance")
        f = ((np.asarray(pts, dtype=float).reshape(-1, 3) - self.origin) / self.pitch)
        shape = np.asarray(self.grid.shape)
        g = np.clip(f - 0.5, 0.0, shape - 1.0 - 1e-6)
        i = np.minimum(g.astype(np.intp), shape - 2)
        t = g - i
        flat = self.sdf.reshape(-1).astype(float)
        s1, s2 = int(shape[1] * shape[2]), int(shape[2])
        base = i[:, 0] * s1 + i[:, 1] * s2 + i[:, 2]
        acc = np.zeros(len(f))
        for dx, wx in ((0, 1 - t[:, 0]), (1, t[:, 0])):
            for dy, wy in ((0, 1 - t[:, 1]), (1, t[:, 1])):
                for dz, wz in ((0, 1 - t[:, 2]), (1, t[:, 2])):
                    acc += wx * wy * wz * flat[base + (dx * s1 + dy * s2 + dz)]
        return acc

    def to_bytes(self) -> bytes:
        buf = io.BytesIO()
        np.savez_compressed(buf, **self.arrays())
        return buf.getvalue()

    @classmethod
    def from_npz(cls, data, prefix: str = "") -> Occupancy:
        shape = tuple(int(s) for s in data[prefix + "shape"])
        grid = np.unpackbits(data[prefix + "grid"], count=int(np.prod(shape))).astype(bool)
        sdf = data.get(prefix + "sdf") if hasattr(data, "get") else (
            data[prefix + "sdf"] if prefix + "sdf" in data.files else None)
        if sdf is not None:
            sdf = np.asarray(sdf, dtype=np.float32)
            if sdf.shape != shape or not np.all(np.isfinite(sdf)):
                raise ValueError("signed distance does not match the grid")
        return cls(np.asarray(data[prefix + "origin"], dtype=float),
                   float(data[prefix + "pitch"]), grid.reshape(shape), sdf)

    def arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """The arrays that :meth:`from_npz` reads back (for one npz holding many sets)."""
        out = {prefix + "origin": self.origin, prefix + "pitch": np.array(self.pitch),
               prefix + "grid": np.packbits(self.grid, axis=None),
               prefix + "shape": np.array(self.grid.shape)}
        if self.sdf is not None:
            out[prefix + "sdf"] = self.sdf
        return out


def empty_grid(lo: np.ndarray, hi: np.ndarray, pitch: float, pad: int = 2) -> Occupancy:
    """An empty grid covering the box [lo, hi] with ``pad`` free voxels on every side."""
    lo = np.asarray(lo, dtype=float) - pad * pitch
    hi = np.asarray(hi, dtype=float) + pad * pitch
    shape = np.maximum(np.ceil((hi - lo) / pitch).astype(int), 1)
    return Occupancy(lo, float(pitch), np.zeros(tuple(shape), dtype=bool))


def mark(occ: Occupancy, pts: np.ndarray) -> None:
    """Set every voxel that a point of ``pts`` (N, 3) falls in (the hit rule), in place."""
    idx = np.floor((pts - occ.origin) / occ.pitch).astype(np.intp)
    shape = np.asarray(occ.grid.shape)
    ok = np.all((idx >= 0) & (idx < shape), axis=-1)
    idx = idx[ok]
    lin = (idx[:, 0] * shape[1] + idx[:, 1]) * shape[2] + idx[:, 2]
    occ.grid.reshape(-1)[lin] = True


def close_and_fill(grid: np.ndarray, closing: int = 1) -> np.ndarray:
    """The closing rule: a binary closing by ``closing`` 26-neighbourhood steps, then
    filling of enclosed cavities (scipy.ndimage.binary_fill_holes)."""
    # lazy: start-up time: scipy.ndimage only to compute a voxel set (not to read one)
    from scipy import ndimage

    if closing > 0:
        st = ndimage.generate_binary_structure(3, 3)
        padded = np.pad(grid, closing + 1)
        padded = ndimage.binary_closing(padded, structure=st, iterations=closing)
        grid = padded[(slice(closing + 1, -closing - 1),) * 3]
    return ndimage.binary_fill_holes(grid)


def grid_coords(points: np.ndarray, poses: np.ndarray, occ: Occupancy) -> np.ndarray:
    """Fractional voxel coordinates (M, K, 3) float32 of ``poses[k] @ points[m]`` in ``occ``.

    One BLAS product: the K rotations (scaled by 1/pitch) are stacked into a (3, 3K) matrix.
    """
    A = (poses[:, :3, :3] / occ.pitch).astype(np.float32)            # (K, 3, 3)
    b = ((poses[:, :3, 3] - occ.origin) / occ.pitch).astype(np.float32)  # (K, 3)
    f = points.astype(np.float32) @ A.transpose(2, 0, 1).reshape(3, -1)  # (M, K*3)
    f += b.reshape(-1)
    return f.reshape(len(points), len(poses), 3)


def _clip_axes(f: np.ndarray, hi) -> None:
    """Clip f (..., 3) to [0, hi[k]] along each coordinate k, in place (one scalar clip per
    column is several times faster than clipping against a broadcast bound array)."""
    zero = np.zeros((), dtype=f.dtype)
    for k in range(3):
        col = f[..., k]
        np.clip(col, zero, np.asarray(hi[k], dtype=f.dtype), out=col)


def _linear_index(f: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """(i0 * shape[1] + i1) * shape[2] + i2 (int32) of the integer parts i = int(f) of
    non-negative fractional coordinates f (..., 3); one column at a time, in place on
    the result (fewer and contiguous temporaries than converting f as a whole)."""
    lin = f[..., 0].astype(np.int32)
    part = np.empty_like(lin)
    for k in (1, 2):
        lin *= shape[k]
        np.copyto(part, f[..., k], casting="unsafe")  # truncation, as astype
        lin += part
    return lin


def flat_index(f: np.ndarray, shape: tuple[int, int, int], check: bool = True) -> np.ndarray:
    """Linear voxel index of fractional coordinates f (..., 3), modified in place.

    ``check``: clip out-of-box coordinates onto the box's outer layer. Every grid
    built by :func:`empty_grid` keeps that layer empty, so a clipped point reads
    as outside. Without ``check`` the caller guarantees the points are in the box.
    """
    if check:
        _clip_axes(f, np.asarray(shape, dtype=np.float32) - 1)
    return _linear_index(f, shape)


def antialiased(occ: Occupancy, sigma: float) -> np.ndarray:
    """The 0/1 occupancy blurred by a Gaussian of ``sigma`` voxels (float32): its 1/2 level
    is a smooth surface through the voxel staircase (scipy.ndimage.gaussian_filter)."""
    # lazy: start-up time: scipy.ndimage only to compute a voxel set (not to read one)
    from scipy import ndimage

    field = occ.grid.astype(np.float32)
    return ndimage.gaussian_filter(field, sigma, mode="constant") if sigma > 0 else field


def cell_state(field: np.ndarray) -> np.ndarray:
    """For each cell of 2x2x2 neighbouring voxel centres: 8 when all corners are above 1/2,
    0 when none is, 1 when the 1/2 level crosses the cell (uint8)."""
    sl = [field[dx:field.shape[0] - 1 + dx, dy:field.shape[1] - 1 + dy, dz:field.shape[2] - 1 + dz]
          for dx in (0, 1) for dy in (0, 1) for dz in (0, 1)]
    lo, hi = np.minimum.reduce(sl), np.maximum.reduce(sl)
    state = np.ones(lo.shape, dtype=np.uint8)
    state[lo > 0.5] = 8
    state[hi <= 0.5] = 0
    return state


def lookup_field(field: np.ndarray, cells: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Membership at fractional voxel coordinates f (..., 3): the trilinear interpolation of
    ``field`` (values at voxel centres) is above 1/2. ``cells`` (:func:`cell_state`) settles
    every point whose cell is all in or all out with one read; only crossing cells are
    interpolated."""
    shape = np.asarray(field.shape)
    g = f - np.float32(0.5)
    _clip_axes(g, (shape - 2).astype(np.float32))
    state = cells.reshape(-1)[_linear_index(g, cells.shape)]
    out = state == 8
    mixed = np.nonzero(state == 1)
    if mixed[0].size:
        gm = g[mixed]
        im = gm.astype(np.int32)
        t = gm - im
        flat = field.reshape(-1)
        s1, s2 = int(shape[1] * shape[2]), int(shape[2])
        base = im[:, 0] * s1 + im[:, 1] * s2 + im[:, 2]
        tx, ty, tz = t[:, 0], t[:, 1], t[:, 2]
        acc = np.zeros(base.shape, dtype=np.float32)
        for dx, wx in ((0, 1 - tx), (1, tx)):
            for dy, wy in ((0, 1 - ty), (1, ty)):
                wxy = wx * wy
                for dz, wz in ((0, 1 - tz), (1, tz)):
                    acc += (wxy * wz) * flat[base + (dx * s1 + dy * s2 + dz)]
        out[mixed] = acc > 0.5
    return out


def push(occ: Occupancy, points: np.ndarray, poses: np.ndarray) -> None:
    """Mark the voxels of ``occ`` hit by ``poses[k] @ points`` for every k (hit rule).

    The caller sizes ``occ`` so that every moved point lies inside it."""
    flat = occ.grid.reshape(-1)
    step = max(1, CHUNK // max(len(poses), 1))
    for m0 in range(0, len(points), step):
        flat[flat_index(grid_coords(points[m0:m0 + step], poses, occ), occ.shape, False)] = True
