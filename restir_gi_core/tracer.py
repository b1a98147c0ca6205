"""Closest-hit and occlusion queries on embreex, plus hit reconstruction.

embreex facts this module is built around: geometry must be complete before
the first ``run()`` (lazy commit), float32 only, ``tnear`` is 0, a ``dists`` array is overwritten in
place, OCCLUDED returns 0 for blocked and -1 for clear, and ``run()`` releases the GIL, so two
threads on halves of a batch nearly double throughput.
"""
from __future__ import annotations

import hashlib
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from embreex import mesh_construction, rtcore_scene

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


# A static part is split off only when it is big enough: below this, building it again costs less
# than tracing every ray against a second BVH (every ray then runs a full query in each).
STATIC_SPLIT_MIN_TRIANGLES = 20000


def _build_scene(v0, v1, v2, robust: bool, indexed=None):
    """A committed Embree scene of triangles v0, v1, v2; indexed: the same triangles as (vertices,
    indices), which embreex copies about twice as fast."""
    scene = rtcore_scene.EmbreeScene(robust=robust)
    if indexed is not None:
        mesh_construction.TriangleMesh(scene, np.ascontiguousarray(indexed[0], np.float32),
                                       np.ascontiguousarray(indexed[1], np.int32))
    else:
        mesh_construction.TriangleMesh(scene, np.ascontiguousarray(np.stack([v0, v1, v2], axis=1), np.float32))
    # Commit now, single-threaded: embreex's lazy commit is not thread-safe.
    scene.run(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32), query="OCCLUDED")
    return scene


class StaticGeometryCache:
    """Keeps the BVH of the geometry that did not change between frames, so static geometry is
    not rebuilt every frame.  An instance is static when its world-space triangles are bitwise
    the same as some instance's in the previous frame; the static BVH is reused while the static set
    stays the same.  One entry: the last frame's."""

    def __init__(self):
        self.prev_hashes: set = set()
        self.key = None
        self.scene = None
        self.lock = threading.Lock()   # tracers built concurrently must not mix one's rows with another's BVH

    def clear(self):
        with self.lock:
            self.prev_hashes, self.key, self.scene = set(), None, None


STATIC_CACHE = StaticGeometryCache()


def _instance_hashes(geom: FlatGeometry):
    """(start, end, digest) of each instance's contiguous block of flat triangles: flattening's
    instance digests where the geometry has them, else a hash of the world vertices."""
    if geom.count == 0:
        return []
    cut = np.flatnonzero(np.diff(geom.instance)) + 1
    starts = np.concatenate([[0], cut])
    ends = np.concatenate([cut, [geom.count]])
    if geom.inst_digest is not None:
        return [(a, b, geom.inst_digest[int(geom.instance[a])]) for a, b in zip(starts.tolist(), ends.tolist())]
    out = []
    for a, b in zip(starts.tolist(), ends.tolist()):
        h = hashlib.sha1()
        for v in (geom.v0, geom.v1, geom.v2):
            h.update(np.ascontiguousarray(v[a:b]).tobytes())
        out.append((a, b, h.digest()))
    return out


def _indexed(geom: FlatGeometry, rows=None):
    """(vertices, indices) of the flat triangles (all, or the rows of the bool mask `rows`, made of
    whole instance blocks) as one indexed mesh, or None when the geometry has no vertex table."""
    if geom.vertices is None or geom.indices is None or geom.inst_vertices is None:
        return None
    if rows is None:
        return geom.vertices, geom.indices
    insts = np.unique(geom.instance[rows])
    ranges = geom.inst_vertices[insts]
    sizes = ranges[:, 1] - ranges[:, 0]
    verts = np.concatenate([geom.vertices[a:b] for a, b in ranges]) if len(insts) else np.zeros((0, 3), np.float32)
    # Each instance's vertices move from its range's start to its place in the new table.
    shift = np.zeros(len(geom.inst_vertices), np.int64)
    shift[insts] = np.concatenate([[0], np.cumsum(sizes)[:-1]]) - ranges[:, 0]
    idx = geom.indices[rows] + shift[geom.instance[rows]][:, None]
    return verts, idx.astype(np.int32)


class Tracer:
    """Embree BVHs over a :class:`FlatGeometry`: one, or a static and a dynamic one (closest hit of
    the two) when enough of the geometry did not change since the previous frame."""

    def __init__(self, geom: FlatGeometry, threads: int | None = None, robust: bool = True,
                 static_cache: StaticGeometryCache | None = None, split_min: int | None = None):
        self.geom = geom
        self.threads = threads or default_threads()
        self.rays_traced = 0            # closest-hit and occlusion rays
        self.occlusion_rays = 0         # occlusion rays alone (shadow and visibility rays)
        self.static_triangles = 0       # triangles in the static BVH (0: no split)
        self.static_reused = False      # the static BVH came from the previous frame
        self._lock = threading.Lock()
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        self._parts = []                # (EmbreeScene, flat index of each primID or None = identity)
        if not geom.count:
            return
        split_min = STATIC_SPLIT_MIN_TRIANGLES if split_min is None else split_min
        if static_cache is None:
            self._parts.append((_build_scene(geom.v0, geom.v1, geom.v2, robust, _indexed(geom)), None))
            return
        with static_cache.lock:
            self._build_split(geom, robust, static_cache, split_min)

    def _build_split(self, geom, robust, static_cache, split_min):
        """A static BVH (cached) plus a dynamic one, or one BVH when too little is static."""
        if geom.count < max(split_min, 1):
            # Too small to ever split: skip hashing the geometry every frame.
            static_cache.prev_hashes = set()
            self._parts.append((_build_scene(geom.v0, geom.v1, geom.v2, robust, _indexed(geom)), None))
            return
        blocks = _instance_hashes(geom)
        static = np.zeros(geom.count, bool)
        key = []
        # With nothing known of the previous frame (the first one), guess that the instances big
        # enough to split off on their own are the ones that will stay: the next frame then finds
        # their BVH built, instead of building it once more for the static part.
        first = not static_cache.prev_hashes
        unchanged = [(a, b, d) for a, b, d in blocks
                     if d in static_cache.prev_hashes or (first and b - a >= split_min)]
        static_cache.prev_hashes = {d for _, _, d in blocks}
        # Keep the cached static BVH while its instances are all still unchanged, in the same order
        # (its primIDs follow that order), unless much more of the geometry has become static.
        cached = static_cache.key[1] if (static_cache.scene is not None and static_cache.key is not None
                                         and static_cache.key[0] == robust) else None
        if cached:
            want = list(cached)
            chosen = []
            for a, b, d in unchanged:
                if len(chosen) < len(want) and d == want[len(chosen)]:
                    chosen.append((a, b, d))
            extra = sum(b - a for a, b, _ in unchanged) - sum(b - a for a, b, _ in chosen)
            if len(chosen) == len(want) and extra < max(split_min, 0.25 * sum(b - a for a, b, _ in chosen)):
                unchanged = chosen
        for a, b, digest in unchanged:
            static[a:b] = True
            key.append(digest)
        if static.sum() < max(split_min, 1):
            self._parts.append((_build_scene(geom.v0, geom.v1, geom.v2, robust, _indexed(geom)), None))
            return
        rows_s = np.flatnonzero(static)
        rows_d = np.flatnonzero(~static)
        key = (robust, tuple(key))
        if static_cache.key == key and static_cache.scene is not None:
            self.static_reused = True
        else:
            static_cache.key = key
            static_cache.scene = _build_scene(geom.v0[rows_s], geom.v1[rows_s], geom.v2[rows_s], robust,
                                              _indexed(geom, static))
        self.static_triangles = len(rows_s)
        self._parts.append((static_cache.scene, rows_s))
        if len(rows_d):
            self._parts.append((_build_scene(geom.v0[rows_d], geom.v1[rows_d], geom.v2[rows_d], robust,
                                             _indexed(geom, ~static)), rows_d))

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
        prim = np.full(n, -1, np.int32)
        t = np.full(n, np.inf, np.float32)
        u = np.zeros(n, np.float32)
        v = np.zeros(n, np.float32)
        if not self._parts or n == 0:
            return Hits(prim, t, u, v)
        o = np.ascontiguousarray(origins, np.float32)
        d = np.ascontiguousarray(dirs, np.float32)
        dist = np.full(n, RAY_TMAX, np.float32) if tmax is None else np.array(tmax, np.float32)
        if len(self._parts) == 1 and self._parts[0][1] is None:
            # One BVH: Embree's arrays are the answer (no merging of parts).
            scene = self._parts[0][0]
            parts = self._split(lambda a, b: scene.run(o[a:b], d[a:b], dists=dist[a:b], output=1), n)
            cat = (lambda k: parts[0][k]) if len(parts) == 1 else (lambda k: np.concatenate([p[k] for p in parts]))
            hit = cat("geomID") >= 0
            return Hits(np.where(hit, cat("primID"), -1).astype(np.int32), np.where(hit, cat("tfar"), np.inf).astype(np.float32),
                        np.where(hit, cat("u"), 0).astype(np.float32), np.where(hit, cat("v"), 0).astype(np.float32))
        for scene, rows in self._parts:
            def run(a, b, scene=scene):
                # embreex overwrites the dists it is given: each part gets its own copy.
                return scene.run(o[a:b], d[a:b], dists=dist[a:b].copy(), output=1)

            parts = self._split(run, n)
            p_prim = np.concatenate([p["primID"] for p in parts]).astype(np.int64)
            p_hit = np.concatenate([p["geomID"] for p in parts]) >= 0
            p_t = np.concatenate([p["tfar"] for p in parts]).astype(np.float32)
            closer = np.flatnonzero(p_hit & (p_t < t))
            if len(closer) == 0:
                continue
            pid = p_prim[closer]
            prim[closer] = pid if rows is None else rows[pid]
            t[closer] = p_t[closer]
            u[closer] = np.concatenate([p["u"] for p in parts])[closer]
            v[closer] = np.concatenate([p["v"] for p in parts])[closer]
            # The next part only needs to look closer than this hit (Embree's tfar).
            dist = np.where(p_hit & (p_t < dist), p_t, dist).astype(np.float32)
        return Hits(prim, t, u, v)

    def occluded(self, origins: np.ndarray, dirs: np.ndarray, tmax: np.ndarray) -> np.ndarray:
        """True where something lies on the segment [0, tmax) of each ray."""
        n = len(origins)
        with self._lock:
            self.rays_traced += n
            self.occlusion_rays += n
        blocked = np.zeros(n, bool)
        if not self._parts or n == 0:
            return blocked
        o = np.ascontiguousarray(origins, np.float32)
        d = np.ascontiguousarray(dirs, np.float32)
        dist = np.ascontiguousarray(tmax, np.float32)
        todo = np.arange(n)
        for scene, _rows in self._parts:
            oo, dd, tt = (o, d, dist) if len(todo) == n else (o[todo], d[todo], dist[todo])

            def run(a, b, scene=scene, oo=oo, dd=dd, tt=tt):
                return scene.run(oo[a:b], dd[a:b], dists=tt[a:b].copy(), query="OCCLUDED")

            hit = np.concatenate(self._split(run, len(todo))) == 0
            blocked[todo[hit]] = True
            todo = todo[~hit]      # a ray blocked by the static part need not test the dynamic one
            if len(todo) == 0:
                break
        return blocked

    # -- hit reconstruction --------------------------------------------------------------------
    def surface(self, hits: Hits, idx: np.ndarray | None = None) -> "Surface":
        """Position (re-evaluated from barycentrics), error bound and normals at hits[idx]."""
        return Surface.at(self.geom, hits.tri if idx is None else hits.tri[idx],
                          hits.u if idx is None else hits.u[idx], hits.v if idx is None else hits.v[idx])


def barycentric_point(geom: FlatGeometry, tri: np.ndarray, b1: np.ndarray, b2: np.ndarray):
    """The float32 point at barycentrics (b1, b2) of flat triangles tri, as every hit is evaluated
    (so a point re-posed from its barycentrics is the one a ray finds), with the float32
    barycentrics (b0, b1, b2) and corners (p0, p1, p2) it came from."""
    b1 = b1.astype(np.float32)
    b2 = b2.astype(np.float32)
    b0 = (np.float32(1) - b1 - b2).astype(np.float32)
    p0 = np.take(geom.v0, tri, axis=0)
    p1 = np.take(geom.v1, tri, axis=0)
    p2 = np.take(geom.v2, tri, axis=0)
    return g.lincomb(b0, p0, b1, p1, b2, p2).astype(np.float32, copy=False), (b0, b1, b2), (p0, p1, p2)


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
    # Where a material's Normal input replaced ns (shading.surface): ns is then that normal on the
    # side of the incoming ray, ns_base the interpolated one on that side, ns_spec the GGX lobe's
    # (Cycles' ensure_valid_specular_reflection), and detail marks the rows.  None elsewhere.
    ns_base: np.ndarray | None = None
    ns_spec: np.ndarray | None = None
    detail: np.ndarray | None = None

    @classmethod
    def at(cls, geom: FlatGeometry, tri: np.ndarray, b1: np.ndarray, b2: np.ndarray) -> "Surface":
        p, (b0, b1, b2), (p0, p1, p2) = barycentric_point(geom, tri, b1, b2)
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
        return Surface(*(None if getattr(self, k) is None else np.take(getattr(self, k), idx, axis=0) for k in
                         ("tri", "b1", "b2", "p", "p_error", "ng", "ns", "material", "ns_base", "ns_spec", "detail")))

    def spawn_rows(self, rows: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Offset origins for rays leaving the points ``rows`` in directions w."""
        return g.offset_ray_origin(np.take(self.p, rows, axis=0), self.p_error[rows], np.take(self.ng, rows, axis=0), w)
