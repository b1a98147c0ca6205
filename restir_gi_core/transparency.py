"""Transparent surfaces (Principled Alpha, the Transparent BSDF), passed as Cycles passes them.

A material's transparency T (RGB, shading.transparency) is the weight of its Transparent BSDF: the
fraction of light that goes straight through.  Cycles treats it as one more closure:

* A path (camera ray or bounce) that reaches such a surface passes it with some probability p and
  weight T / p, or stops there with weight 1 / (1 - p) and scatters off the rest of the material
  (whose other closures carry the opaque share already, e.g. a Principled BSDF scaled by its
  Alpha).  We take p = mean(T): cut-outs (T = 0 or 1) are then passed or hit with certainty.  A
  pass is a transparent bounce: it counts against ``transparent_max_bounces``, not against the
  bounces of the path, and keeps the direction, so the MIS pdf of the previous real vertex still
  applies to the emitters found beyond it (Cycles keeps mis_ray_pdf across transparent bounces).
  The pass that reaches the limit ends the path at the next surface, after its emission (Cycles'
  PATH_RAY_TERMINATE_ON_NEXT_SURFACE; a limit of 0 still lets one surface be passed, as there).
* A shadow ray is scaled by the T of every surface on its segment and blocked by any opaque one,
  or by more surfaces than the path has transparent bounces left (Cycles' transparent shadows:
  ``transparent_max_bounces`` minus the passes so far).

Emission of a passed surface is collected by the caller (``on_pass``), as Cycles shades a surface's
emission before choosing its closure.
"""
from __future__ import annotations

import numpy as np

from . import geometry as g
from . import rng as rng_mod
from . import shading
from .tracer import Hits, Surface

# Dimensions of the "transparency" random stream per vertex: one per transparent bounce.
_PASSES_PER_VERTEX = 64


def pass_probability(T: np.ndarray) -> np.ndarray:
    """Probability of passing a surface of transparency T: mean(T), clamped to [0, 1]."""
    return np.clip(T.mean(axis=1), 0, 1).astype(np.float64)


def _beyond(ctx, hits: Hits, rows: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Ray origins just past the surface points hits[rows] along d (offset to the far side)."""
    surf = Surface.at(ctx.geom, hits.tri[rows], hits.u[rows], hits.v[rows])
    return surf.spawn_rows(np.arange(len(rows)), np.take(d, rows, axis=0)), surf


def pass_surfaces(ctx, o, d, tmax, hits: Hits, beta, keys, vertex: int, passes, on_pass=None):
    """Let each path pass the transparent surfaces its ray meets (module doc).  o, d, tmax: the rays
    that found hits (t along them); beta (N, 3) float32 and passes (N,) int (transparent bounces so
    far) are updated in place.  on_pass(rows, hits, t_from) runs for the paths that pass a surface,
    before their weight changes: their rays cross (t_from, hits.t) up to it.

    Returns (hits with t along the original rays, where each path stopped; t_from: where the last
    segment of each ray began; choice: the probability of the pass and stop decisions taken;
    weight: (N, 3) their weights, passes and stop; stop_weight: (N,) the stop's own 1 / (1 - p),
    which beta does not include yet: it weighs what the path scatters there, not the surface's
    emission, which is collected whichever way the path goes)."""
    n = len(o)
    weight = np.ones((n, 3), np.float32)
    stop_weight = np.ones(n, np.float32)
    tri = hits.tri.copy()
    t = hits.t.astype(np.float32).copy()
    u, v = hits.u.copy(), hits.v.copy()
    t_from = np.zeros(n, np.float32)
    choice = np.ones(n)
    limit = ctx.settings.transparent_max_bounces
    todo = np.flatnonzero(tri >= 0)
    for k in range(limit + 2):
        # Paths that used up their transparent bounces stop at whatever they reach (emission only).
        ended = todo[(passes[todo] > 0) & (passes[todo] >= limit)]
        stop_weight[ended] = 0
        todo = todo[~((passes[todo] > 0) & (passes[todo] >= limit))]
        todo = todo[ctx.mt.transparent[np.take(ctx.geom.material, tri[todo])]]
        if len(todo) == 0:
            break
        T = shading.transparency(ctx, tri[todo], u[todo], v[todo])
        p = pass_probability(T)
        r = rng_mod.uniform(keys[todo], "transparency", vertex * _PASSES_PER_VERTEX + k, 1)[:, 0]
        go = r < p
        stop, cross = todo[~go], todo[go]
        # Stopping: the opaque share, chosen with probability 1 - p (0 < p < 1 only).
        q = 1 - p[~go]
        inv_q = (1 / np.where(q > 0, q, 1)).astype(np.float32)
        stop_weight[stop] = inv_q
        weight[stop] = g.scale(np.take(weight, stop, axis=0), inv_q)
        choice[stop] *= q
        if len(cross) == 0:
            break
        cur = Hits(tri, t, u, v)
        if on_pass is not None:
            on_pass(cross, cur, t_from)
        pc, Tc = p[go], T[go]
        f = (Tc / pc[:, None]).astype(np.float32)
        beta[cross] = np.take(beta, cross, axis=0) * f
        weight[cross] = np.take(weight, cross, axis=0) * f
        choice[cross] *= pc
        passes[cross] += 1
        start, _surf = _beyond(ctx, cur, cross, d)
        # Distance along the original ray to the new start, so t stays measured from o.
        t0 = g.dot(start - np.take(o, cross, axis=0), np.take(d, cross, axis=0)).astype(np.float32)
        left = np.maximum(np.take(tmax, cross) - t0, 0).astype(np.float32)
        nh = ctx.tracer.intersect(start, np.take(d, cross, axis=0), left)
        t_from[cross] = t0
        tri[cross] = nh.tri
        t[cross] = np.where(nh.hit, t0 + nh.t, np.inf)
        u[cross], v[cross] = nh.u, nh.v
        todo = cross[nh.hit]
    return Hits(tri, t, u, v), t_from, choice, weight, stop_weight


class Visibility:
    """Occlusion through transparent surfaces: what the resampling passes and next-event estimation
    ask of a frame whose scene has alpha (the tracer answers directly otherwise)."""

    def __init__(self, ctx):
        self.ctx = ctx

    def occluded(self, o, d, tmax) -> np.ndarray:
        """True where the segment is blocked: T = 0 (opaque surface, or too many transparent ones)."""
        return ~(transmittance(self.ctx, o, d, tmax).max(axis=1) > 0)


def transmittance(ctx, o: np.ndarray, d: np.ndarray, tmax: np.ndarray, used=None) -> np.ndarray:
    """(N, 3) float32 fraction of light that gets through the segments [0, tmax) of rays (o, d):
    the product of the transparency of every surface on them, 0 past an opaque one or past more
    surfaces than transparent_max_bounces minus used (the transparent bounces of the paths the
    rays leave, (N,) or None).  One occlusion query settles the clear segments."""
    n = len(o)
    out = np.ones((n, 3), np.float32)
    if n == 0:
        return out
    blocked = np.flatnonzero(ctx.tracer.occluded(o, d, tmax))
    if len(blocked) == 0 or not ctx.plan.alpha:
        out[blocked] = 0
        return out
    oo, dd = np.take(o, blocked, axis=0).astype(np.float32), np.take(d, blocked, axis=0).astype(np.float32)
    left = np.asarray(tmax, np.float32)[blocked].copy()
    allowed = np.full(len(blocked), ctx.settings.transparent_max_bounces, np.int64)
    if used is not None:
        allowed = np.maximum(allowed - np.asarray(used)[blocked], 0)
    live = np.arange(len(blocked))
    for k in range(ctx.settings.transparent_max_bounces + 1):
        hits = ctx.tracer.intersect(oo[live], dd[live], left[live])
        h = hits.hit
        rows = live[h]
        if len(rows) == 0:
            break
        idx = np.flatnonzero(h)
        mat = np.take(ctx.geom.material, hits.tri[idx])
        T = np.zeros((len(idx), 3), np.float32)
        see = np.flatnonzero(ctx.mt.transparent[mat])
        if len(see):
            T[see] = shading.transparency(ctx, hits.tri[idx[see]], hits.u[idx[see]], hits.v[idx[see]])
        T[k >= allowed[rows]] = 0
        out[blocked[rows]] *= T
        go = T.max(axis=1) > 0
        rows, idx = rows[go], idx[go]
        if len(rows) == 0:
            break
        sub = Hits(hits.tri[idx], hits.t[idx], hits.u[idx], hits.v[idx])
        start, _ = _beyond(ctx, sub, np.arange(len(idx)), dd[rows])
        left[rows] = np.maximum(left[rows] - g.dot(start - oo[rows], dd[rows]), 0)
        oo[rows] = start
        live = rows
    return out
