"""GI reservoirs: the per-pixel storage of ReSTIR GI (a structure of arrays).

A reservoir holds one sample, the reconnection vertex x_s with its outgoing radiance L_o, and the
state of resampled importance sampling (Ouyang et al. 2021, Alg. 1): w_sum, M (a float, the
confidence) and the contribution weight W = w_sum / (M p_hat) (Eq. 7), which lives in the solid-angle
measure of the pixel that holds the reservoir (its estimate is f W, Eq. 8).  x_s is also stored as (instance, primitive, barycentrics) so it
can be re-posed on the next frame, and with the random key of its path suffix so L_o can be replayed.
Weights are float64; the sample point and its normal are float32 like every surface point (the
difference of two float32 points is exact to float32 rounding, and the shifts run faster in
float32: shift.reconnection), and so is L_o, a stored result that is never accumulated into.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .path_record import PathRecord


_PATH_FIELDS = ("path_pt", "path_kind", "path_tri")


@dataclass
class Reservoirs:
    xs: np.ndarray        # (N, 3) float32 sample point (a surface point, like the hits and x_v it meets)
    ns: np.ndarray        # (N, 3) float32 unit geometric normal at x_s, facing the side it was seen from
    Lo: np.ndarray        # (N, 3) float32 radiance leaving x_s towards the holder (a path tracer's result)
    s_inst: np.ndarray    # (N,) int32 instance of x_s (-1: no sample)
    s_prim: np.ndarray    # (N,) int32 triangle of x_s within its mesh
    s_b1: np.ndarray      # (N,) float32 barycentrics of x_s
    s_b2: np.ndarray
    s_key: np.ndarray     # (N,) uint64 random key of the suffix path from x_s
    s_rough: np.ndarray   # (N,) bool: x_s rough enough for reconnection (Lambertian L_o)
    s_side: np.ndarray    # (N,) int8 +1/-1: the side of the triangle's normal L_o leaves from
    wsum: np.ndarray      # (N,) float64
    M: np.ndarray         # (N,) float64 confidence
    W: np.ndarray         # (N,) float64 contribution weight
    age: np.ndarray       # (N,) int32 frames since the sample was created
    # The sample seen from the holder's visible point in the frame that resampled it: its target p_hat
    # (visibility included where tested) and cos phi / d^2 at x_s, the holder's half of every
    # reconnection Jacobian from here (resampling.reconnection).  Kept so that no later stage --
    # spatial reuse, the next frame's temporal pass -- evaluates them again.
    p_hat: np.ndarray     # (N,) float64
    jterm: np.ndarray     # (N,) float64
    # The suffix path that produced L_o (path_record.PathRecord, K vertices): lets a temporal replay be
    # skipped where nothing along the path changed.
    path_pt: np.ndarray   # (N, 2K, 3) float32
    path_kind: np.ndarray  # (N, 2K) int8
    path_tri: np.ndarray  # (N, K) int32

    @classmethod
    def empty(cls, n: int, path_vertices: int = 0) -> "Reservoirs":
        z3 = np.zeros((n, 3), np.float32)
        rec = PathRecord.empty(n, path_vertices)
        return cls(z3, z3.copy(), z3.copy(), np.full(n, -1, np.int32), np.full(n, -1, np.int32),
                   np.zeros(n, np.float32), np.zeros(n, np.float32), np.zeros(n, np.uint64), np.zeros(n, bool),
                   np.ones(n, np.int8), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n, np.int32),
                   np.zeros(n), np.zeros(n), rec.pt, rec.kind, rec.tri)

    def __len__(self):
        return len(self.W)

    @property
    def has_sample(self) -> np.ndarray:
        return (self.s_inst >= 0) & (self.W > 0)

    def _select(self, pick, n: int, paths: bool) -> "Reservoirs":
        """pick(array) of every field; paths=False leaves the path records out (empty, K = 0)."""
        out = {f.name: pick(getattr(self, f.name)) for f in fields(self) if paths or f.name not in _PATH_FIELDS}
        if not paths:
            rec = PathRecord.empty(n, 0)
            out.update(path_pt=rec.pt, path_kind=rec.kind, path_tri=rec.tri)
        return Reservoirs(**out)

    def take(self, idx: np.ndarray, paths: bool = True) -> "Reservoirs":
        """Rows idx; paths=False when the caller reads only a few path records (``path(rows)`` on
        the source)."""
        return self._select(lambda a: np.take(a, idx, axis=0), len(idx), paths)

    def rows_copy(self, a: int, b: int, paths: bool = True) -> "Reservoirs":
        """A copy of rows a..b-1 (paths as in take)."""
        return self._select(lambda arr: arr[a:b].copy(), b - a, paths)

    def copy(self) -> "Reservoirs":
        return Reservoirs(**{f.name: getattr(self, f.name).copy() for f in fields(self)})

    def put(self, rows: np.ndarray, other: "Reservoirs", other_rows: np.ndarray | None = None):
        """self[rows] = other[other_rows] (all fields)."""
        for f in fields(self):
            src = getattr(other, f.name)
            getattr(self, f.name)[rows] = src if other_rows is None else src[other_rows]

    def sample_fields(self, paths: bool = True):
        return ("xs", "ns", "Lo", "s_inst", "s_prim", "s_b1", "s_b2", "s_key", "s_rough", "s_side", "age") + (
            _PATH_FIELDS if paths else ())

    def path(self, rows=None):
        """The recorded suffix paths (of rows)."""
        if rows is None:
            return PathRecord(self.path_pt, self.path_kind, self.path_tri)
        return PathRecord(*(np.take(a, rows, axis=0) for a in (self.path_pt, self.path_kind, self.path_tri)))

    def set_path(self, rows, rec):
        self.path().put(rows, rec)

    def arrays(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}
