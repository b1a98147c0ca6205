"""What a path suffix touched, and whether a scene change since then can alter it.

A temporal shift replays the suffix from x_s with its stored random key in the other frame's scene
(``path_tracer.replay_suffix``).  The replay is deterministic, so it reproduces the stored path exactly
unless that path meets something that differs between the two frames.  Where only some objects
move (the common animation: a camera and a few objects in a static set), most suffixes never come
near them, and their replays return bit-identical radiance.
This module lets the temporal pass skip those replays without changing the estimator:

* ``PathRecord`` -- filled by ``path_tracer.trace_paths`` -- keeps, per path, the surface vertex of
  each bounce (its triangle and position, or the direction of a ray that escaped) and the far end of
  each vertex's shadow ray (a point, or the direction of a distant light).
* ``SceneChange`` holds the triangles of every instance that differs between two frames, in both
  frames' positions, in one small BVH.  A recorded path is *unchanged* when no vertex lies on such
  an instance and none of its segments (extensions and shadow rays, slightly lengthened) meets one
  of those triangles.  Lights, world, materials, the effects plan and the scene radius (which sets
  the light-choice weights) must be the same, and the flat triangle layout too (the recorded
  triangle indices must mean the same in both frames); otherwise every path counts as changed.

The replay also depends on the receiver through the direction into x_s, so only a Lambertian x_s
may skip it, and only while its shading normal faces both receivers (the diffuse lobe sees that
direction only through the sign of its cosine; an interpolated normal can face away from a
receiver the geometric normal faces); temporal_reuse.receiver_independent checks that.  A change
of lights, world or materials makes the stored L_o stale before any skip is considered.  A skip
leaves the estimator as it is up to float rounding: it returns the stored radiance where the
replay would recompute the same path.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import geometry as g
from .tracer import RAY_TMAX, _build_scene

NONE, POINT, DIRECTION = 0, 1, 2    # kinds of recorded positions
_REACH = 1e-3                        # segments are lengthened by this fraction (conservative test) ...
_REACH_ABS = 1e-5                    # ... plus this fraction of the origin's magnitude (float32 rounding)


@dataclass
class PathRecord:
    """Per path: vertices pt[:K] (kind POINT: surface hit, DIRECTION: the ray escaped) and shadow-ray
    ends pt[K:] of the same vertices; tri: triangle of each vertex (-1 none).  Stored per row, as
    reservoir fields path_pt (N, 2K, 3) float32, path_kind (N, 2K) int8, path_tri (N, K) int32."""
    pt: np.ndarray
    kind: np.ndarray
    tri: np.ndarray
    # Storage row of each path (None: path i is row i); lets a tracer write its paths straight into
    # a larger record, such as a chunk's reservoirs, without a temporary record and a copy.
    rows: np.ndarray | None = None

    def _at(self, paths: np.ndarray) -> np.ndarray:
        return paths if self.rows is None else np.take(self.rows, paths)

    @classmethod
    def empty(cls, n: int, k: int) -> "PathRecord":
        return cls(np.zeros((n, 2 * k, 3), np.float32), np.zeros((n, 2 * k), np.int8), np.full((n, k), -1, np.int32))

    def put(self, rows, other: "PathRecord", other_rows=slice(None)):
        """self[rows] = other[other_rows]."""
        self.pt[rows], self.kind[rows], self.tri[rows] = other.pt[other_rows], other.kind[other_rows], other.tri[other_rows]

    @property
    def vertices(self) -> int:
        return self.tri.shape[1]

    def vertex(self, k: int, rows: np.ndarray, tri: np.ndarray, p: np.ndarray):
        rows = self._at(rows)
        self.pt[rows, k] = p
        self.kind[rows, k] = POINT
        self.tri[rows, k] = tri

    def escape(self, k: int, rows: np.ndarray, d: np.ndarray):
        rows = self._at(rows)
        self.pt[rows, k] = d
        self.kind[rows, k] = DIRECTION

    def shadow(self, k: int, rows: np.ndarray, p: np.ndarray, wi: np.ndarray, dist: np.ndarray):
        """The shadow ray from vertex k of paths `rows` towards wi over dist (inf: a direction)."""
        rows = self._at(rows)
        far = np.isfinite(dist)
        j = self.vertices + k
        # far: p + dist wi; else wi alone (column products, no (N, 1) broadcast)
        end = g.scale(p, far.astype(np.float32))
        end += g.scale(wi, np.where(far, dist, 1).astype(np.float32))
        self.pt[rows, j] = end
        self.kind[rows, j] = np.where(far, POINT, DIRECTION)


def _blocks(geom):
    """(start, end) of each instance's run of flat triangles, by instance index."""
    out = {}
    if geom.count:
        cut = np.flatnonzero(np.diff(geom.instance)) + 1
        for a, b in zip(np.concatenate([[0], cut]).tolist(), np.concatenate([cut, [geom.count]]).tolist()):
            out[int(geom.instance[a])] = (a, b)
    return out


class SceneChange:
    """The instances that differ between two frames of one flat layout, as one BVH (see module doc)."""

    def __init__(self, changed_tri: np.ndarray, v0, v1, v2):
        self.changed_tri = changed_tri          # (T,) bool per flat triangle (same layout in both frames)
        self.triangles = len(v0)
        # float32 rounding of the recorded positions, at the scale of the changed triangles
        self.margin = np.float32(_REACH_ABS * max(1.0, float(np.abs(v0).max())) if len(v0) else 0.0)
        self._scene = _build_scene(v0, v1, v2, True) if len(v0) else None

    @classmethod
    def between(cls, prev_geom, cur_geom, prev_keys, cur_keys, prev_lighting, cur_lighting, emissive_material):
        """None when a path cannot be shown unchanged (lighting or layout differ, an emitter moved).
        emissive_material: (M,) bool over the material table (the same in both frames: it is part
        of the lighting signature)."""
        if prev_lighting is None or prev_lighting != cur_lighting or list(prev_keys) != list(cur_keys):
            return None
        if (prev_geom.count != cur_geom.count or not np.array_equal(prev_geom.instance, cur_geom.instance)
                or not np.array_equal(prev_geom.primitive, cur_geom.primitive)):
            return None
        changed_tri = np.zeros(cur_geom.count, bool)
        pb, cb = _blocks(prev_geom), _blocks(cur_geom)
        if pb != cb:
            return None
        for inst, (a, b) in cb.items():
            if not all(np.array_equal(getattr(prev_geom, k)[a:b], getattr(cur_geom, k)[a:b])
                       for k in ("v0", "v1", "v2", "material", "smooth", "corner_normals")):
                changed_tri[a:b] = True
        rows = np.flatnonzero(changed_tri)
        if len(rows) and (emissive_material[cur_geom.material[rows]].any()
                          or emissive_material[prev_geom.material[rows]].any()):
            return None      # a moving emitter changes every light sample
        v = [np.concatenate([getattr(prev_geom, k)[rows], getattr(cur_geom, k)[rows]]) for k in ("v0", "v1", "v2")]
        return cls(changed_tri, *v)

    def unchanged(self, pt: np.ndarray, kind: np.ndarray, tri: np.ndarray, pt_rows=None) -> np.ndarray:
        """(N,) bool: the recorded paths (reservoir rows of path_pt / path_kind / path_tri) meet nothing
        that changed.  pt_rows: the rows of pt that kind and tri were taken from (None: the same rows)."""
        n, k = tri.shape
        ok = ~(self.changed_tri[np.maximum(tri, 0)] & (tri >= 0)).any(axis=1)
        if self._scene is None or n == 0 or k == 0:
            return ok
        # Segment s leaves vertex start_col[s] towards position end_col[s]: the next vertex (extensions,
        # s < k - 1) or a shadow-ray end.  Gathered by flat index, without copying whole records.
        start_col = np.concatenate([np.arange(k - 1), np.arange(k)])
        end_col = np.concatenate([np.arange(1, k), np.arange(k, 2 * k)])
        live = (kind[:, start_col] == POINT) & (kind[:, end_col] != NONE)
        row, seg_i = np.nonzero(live)
        if len(row) == 0:
            return ok
        flat = pt.reshape(-1, 3)
        base = (row if pt_rows is None else np.take(pt_rows, row)) * (2 * k)
        o = np.take(flat, base + start_col[seg_i], axis=0)
        e = np.take(flat, base + end_col[seg_i], axis=0)
        finite = kind.reshape(-1)[row * (2 * k) + end_col[seg_i]] == POINT
        seg = e - g.scale(o, finite.astype(np.float32))       # an escape's "end" is its direction
        length = np.sqrt(g.dot(seg, seg))
        d = g.scale(seg, 1 / np.where(length > 0, length, 1)).astype(np.float32, copy=False)
        # The margin covers float32 rounding at the larger of the path's and the moved triangles' scale.
        margin = np.maximum(self.margin, np.float32(_REACH_ABS) * g.row_max(np.abs(o)))
        reach = np.where(finite, length * np.float32(1 + _REACH) + margin, RAY_TMAX).astype(np.float32)
        cast = np.flatnonzero(length > 0)        # a zero-length segment meets nothing (and has no direction)
        if len(cast) < len(length):
            o, d, reach, row = np.take(o, cast, axis=0), np.take(d, cast, axis=0), reach[cast], row[cast]
        blocked = self._scene.run(np.ascontiguousarray(o), np.ascontiguousarray(d), dists=reach, query="OCCLUDED") == 0
        ok[row[blocked]] = False
        return ok
