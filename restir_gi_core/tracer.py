"""Closest-hit and occlusion queries on embreex, plus hit reconstruction.

embreex facts this module is built around (performance reference): geometry must be complete before
the first ``run()`` (lazy commit), float32 only, ``tnear`` is 0, a ``dists`` array is overwritten in
place, OCCLUDED returns 0 for blocked and -1 for clear, and ``run()`` releases the GIL, so two
threads on halves of a batch nearly double throughput.
"""
from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from . import geometry as g
from .parallel import in_worker
from .scene import FlatGeometry

RAY_TMAX = np.float32(1e30)
SHADOW_EPSILON = np.float32(1e-4)   # pbrt-v4: shadow rays stop at (1 - eps) of the segment
_MIN_SPLIT = 4096                   # below this a second thread costs more than it saves


def default_threads() -> int:
    return max(1, min(2, os.cpu_count() or 1))


@dataclass
class Hits:
    """Closest hits of a batch of rays. ``tri`` is -1 on a miss; the rest is valid where tri >= 0."""
    tri: np.ndarray      # (N,) int32 index into FlatGeometry
    t: np.ndarray        # (N,) float32
    u: np.ndarray        # (N,) float32 barycentric of v1
    v: np.ndarray        # (N,) float32 barycentric of v2

    @property
    def hit(self) -> np.ndarray:
        return self.tri >= 0


class Tracer:
    """An embreex scene over a :class:`FlatGeometry`, built once per geometry change."""

    def __init__(self, geom: FlatGeometry, threads: int | None = None, robust: bool = True):
        from embreex import rtcore_scene, mesh_construction
        self.geom = geom
        self.threads = threads or default_threads()
        self.rays_traced = 0
        self._lock = threading.Lock()
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        self._scene = None
        if geom.count:
            self._scene = rtcore_scene.EmbreeScene(robust=robust)
            verts = np.ascontiguousarray(np.stack([geom.v0, geom.v1, geom.v2], axis=1), np.float32)
            mesh_construction.TriangleMesh(self._scene, verts)
            # Commit now, single-threaded: embreex's lazy commit is not thread-safe.
            self._scene.run(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32), query="OCCLUDED")

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=False)
            self._pool = None

    # -- queries -----------------------------------------------------------------------------
    def _split(self, fn, n):
        if self._pool is None or n < _MIN_SPLIT or in_worker():
            return [fn(0, n)]
        bounds = np.linspace(0, n, self.threads + 1).astype(int)
        futures = [self._pool.submit(fn, a, b) for a, b in zip(bounds[:-1], bounds[1:])]
        return [f.result() for f in futures]

    def intersect(self, origins: np.ndarray, dirs: np.ndarray, tmax: np.ndarray | None = None) -> Hits:
        n = len(origins)
        with self._lock:
            self.rays_traced += n
        if self._scene is None or n == 0:
            return Hits(np.full(n, -1, np.int32), np.full(n, np.inf, np.float32),
                        np.zeros(n, np.float32), np.zeros(n, np.float32))
        o = np.ascontiguousarray(origins, np.float32)
        d = np.ascontiguousarray(dirs, np.float32)
        dist = np.full(n, RAY_TMAX, np.float32) if tmax is None else np.array(tmax, np.float32)

        def run(a, b):
            return self._scene.run(o[a:b], d[a:b], dists=dist[a:b].copy(), output=1)

        parts = self._split(run, n)
        prim = np.concatenate([p["primID"] for p in parts]).astype(np.int32)
        geom_id = np.concatenate([p["geomID"] for p in parts])
        prim[geom_id < 0] = -1
        t = np.concatenate([p["tfar"] for p in parts]).astype(np.float32)
        u = np.concatenate([p["u"] for p in parts]).astype(np.float32)
        v = np.concatenate([p["v"] for p in parts]).astype(np.float32)
        t[prim < 0] = np.inf
        return Hits(prim, t, u, v)

    def occluded(self, origins: np.ndarray, dirs: np.ndarray, tmax: np.ndarray) -> np.ndarray:
        """True where something lies on the segment [0, tmax) of each ray."""
        n = len(origins)
        with self._lock:
            self.rays_traced += n
        if self._scene is None or n == 0:
            return np.zeros(n, bool)
        o = np.ascontiguousarray(origins, np.float32)
        d = np.ascontiguousarray(dirs, np.float32)
        dist = np.ascontiguousarray(tmax, np.float32)

        def run(a, b):
            return self._scene.run(o[a:b], d[a:b], dists=dist[a:b].copy(), query="OCCLUDED")

        res = np.concatenate(self._split(run, n))
        return res == 0

    # -- hit reconstruction --------------------------------------------------------------------
    def surface(self, hits: Hits, idx: np.ndarray | None = None) -> "Surface":
        """Position (re-evaluated from barycentrics), error bound and normals at hits[idx]."""
        return Surface.at(self.geom, hits.tri if idx is None else hits.tri[idx],
                          hits.u if idx is None else hits.u[idx], hits.v if idx is None else hits.v[idx])


@dataclass
class Surface:
    """Geometry at a set of surface points (all rows valid)."""
    tri: np.ndarray
    b1: np.ndarray
    b2: np.ndarray
    p: np.ndarray        # float32 (N, 3)
    p_error: np.ndarray  # float32 (N,) isotropic error bound of p
    ng: np.ndarray       # unit geometric normal (as stored, not yet flipped)
    ns: np.ndarray       # unit shading normal (interpolated corner normals or ng)
    material: np.ndarray

    @classmethod
    def at(cls, geom: FlatGeometry, tri: np.ndarray, b1: np.ndarray, b2: np.ndarray) -> "Surface":
        b1 = b1.astype(np.float32)
        b2 = b2.astype(np.float32)
        b0 = (np.float32(1) - b1 - b2).astype(np.float32)
        p0 = np.take(geom.v0, tri, axis=0)
        p1 = np.take(geom.v1, tri, axis=0)
        p2 = np.take(geom.v2, tri, axis=0)
        p = g.lincomb(b0, p0, b1, p1, b2, p2).astype(np.float32, copy=False)
        err = g.point_error_bound(b0, b1, b2, p0, p1, p2).astype(np.float32)
        ng = np.take(geom.ng, tri, axis=0)
        smooth = np.take(geom.smooth, tri)
        ns = ng.copy()
        if smooth.any():
            si = np.flatnonzero(smooth)
            cn = np.take(geom.corner_normals, tri[si], axis=0)
            n = g.lincomb(b0[si], cn[:, 0], b1[si], cn[:, 1], b2[si], cn[:, 2])
            ns[si] = g.safe_normalize(n)
        return cls(tri, b1, b2, p, err, ng, ns, np.take(geom.material, tri))

    def take(self, idx: np.ndarray) -> "Surface":
        return Surface(*(np.take(getattr(self, k), idx, axis=0) for k in
                         ("tri", "b1", "b2", "p", "p_error", "ng", "ns", "material")))

    def spawn(self, w: np.ndarray) -> np.ndarray:
        """Offset origins for rays leaving these points in directions w."""
        return g.offset_ray_origin(self.p, self.p_error, self.ng, w)

    def spawn_rows(self, rows: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Offset origins for rays leaving the points ``rows`` in directions w."""
        return g.offset_ray_origin(self.p[rows], self.p_error[rows], self.ng[rows], w)
