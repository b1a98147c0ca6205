"""ReSTIR DI (Bitterli et al. 2020) at each pixel's visible point x_v: a reservoir holding one light
sample, chosen by resampled importance sampling (RIS) among light-sampler candidates and the
pixel's BSDF ray, reused from the previous frame (temporal reuse, by the exact motion of ReSTIR
GI's temporal pass) and optionally from neighbouring pixels (spatial reuse, Alg. 4 with pairwise
MIS as ReSTIR GI's).

A light sample y is a point on a light (an area lamp, an emissive triangle, a sphere lamp), a delta
point light, or a direction (the sun, the world).  Its contribution at a receiver x is

    F(x, y) = f(x, w_i) |cos| Le(y -> x) V(x, y)     (Cycles' eval f |cos|; Le times 1/d^2 for a delta point),

measured in the solid angle of x.  The target is p_hat = |F| (the norm of its RGB, as in shift.py);
the initial RIS tests every candidate's V and takes p_hat V (so a reservoir only ever holds a
sample its pixel sees), reuse resamples without V and tests the sample it chose.  Moving a
surface point from receiver p to receiver q changes solid angle by
J = (cos_y,q / d_q^2) / (cos_y,p / d_p^2), the reconnection Jacobian of ReSTIR GI with x_s on the
light (a delta point and a direction keep their measure: J = 1).  The estimator is F(x_v, y) W
with W = w_sum / p_hat(y) (Eq. 6-7).

Where it runs (``eligible``): receivers whose reflected light a light sample alone estimates without
unbounded weights: diffuse and rough surfaces (ReSTIR GI's rough_enough) that refract nothing and
lie farther than a few radii from an area-sampled emitter (LightSet.near_area_emitter).  Every other
pixel keeps the path tracer's direct light (NEE + BSDF ray with MIS).  The choice depends on the
material and the geometry only, so the mixture stays unbiased.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from . import bsdf
from . import geometry as g
from . import microfacet as mf
from . import rng as rng_mod
from . import shading
from .gbuffer import Receivers, similar
from .lights import DELTA_HALF_ANGLE, receiver_normals
from .resampling import combine, contribution_weight, pick, select_clean
from .shift import jacobian_from_terms, jacobian_ok, receiver_origins, rgb_norm, rough_enough
from .temporal_reuse import previous_pixels
from .tracer import RAY_TMAX, SHADOW_EPSILON, barycentric_point
from .transparency import transmittance

NONE, SURFACE, POINT, DIRECTION = 0, 1, 2, 3
DI_M_CAP = 500.0


@dataclass
class LightReservoirs:
    """One light sample per pixel (kind NONE: empty) and its RIS weights."""
    kind: np.ndarray     # (N,) int8
    light: np.ndarray    # (N,) int32 LightSet entry
    tri: np.ndarray      # (N,) int32 emissive triangle (-1: none)
    y: np.ndarray        # (N, 3) float64 point on the light, or unit direction towards it
    ny: np.ndarray       # (N, 3) float32 emitting normal at y (SURFACE; either side for triangles)
    Le: np.ndarray       # (N, 3) float32 emitted radiance (intensity for POINT, irradiance for a delta sun)
    W: np.ndarray        # (N,) float64 contribution weight
    M: np.ndarray        # (N,) float64 confidence
    p_hat: np.ndarray    # (N,) float64 target at the holder
    jterm: np.ndarray    # (N,) float64 cos_y / d^2 at the holder (1: measure kept)
    # Where y lies on an emissive triangle: its instance, primitive and barycentrics, by which the
    # temporal pass finds the point on the next frame's geometry.
    inst: np.ndarray     # (N,) int32
    prim: np.ndarray     # (N,) int32
    b1: np.ndarray       # (N,) float32
    b2: np.ndarray       # (N,) float32

    @classmethod
    def empty(cls, n: int) -> "LightReservoirs":
        return cls(np.zeros(n, np.int8), np.full(n, -1, np.int32), np.full(n, -1, np.int32), np.zeros((n, 3)),
                   np.zeros((n, 3), np.float32), np.zeros((n, 3), np.float32), np.zeros(n), np.zeros(n), np.zeros(n),
                   np.ones(n), np.full(n, -1, np.int32), np.full(n, -1, np.int32), np.zeros(n, np.float32),
                   np.zeros(n, np.float32))

    def __len__(self) -> int:
        return len(self.kind)

    def take(self, idx) -> "LightReservoirs":
        return LightReservoirs(**{f.name: np.take(getattr(self, f.name), idx, axis=0) for f in fields(self)})

    def put(self, idx, src: "LightReservoirs"):
        for f in fields(self):
            getattr(self, f.name)[idx] = getattr(src, f.name)

    def copy(self) -> "LightReservoirs":
        return LightReservoirs(**{f.name: getattr(self, f.name).copy() for f in fields(self)})


def eligible(ctx, lob, xv: np.ndarray, bsdf_candidates: bool) -> np.ndarray:
    """(R,) bool: surface points xv with BSDF lobes lob whose direct light ReSTIR DI estimates
    (module doc).  With a BSDF-sampled candidate (MIS bounds every candidate's weight): every
    surface without a refracting or singular lobe.  Without one: diffuse and rough surfaces away
    from area-sampled emitters.  Asked of the camera paths' first vertices, which then take no
    light sample of their own (path_tracer.trace_paths skip_first_nee)."""
    if bsdf_candidates:
        ok = ~lob.transmissive()
        if lob.mf is not None:
            ok &= ~np.any(lob.present() & (lob.mf.alpha.astype(np.float64) ** 2 <= mf.ROUGHNESS_SQ_THRESH), axis=1)
        return ok
    ok = rough_enough(lob) & ~lob.transmissive()
    if ok.any():
        ok &= ~ctx.lights.near_area_emitter(xv)
    return ok


# -- a light sample at receivers ------------------------------------------------------------------
def _fcos(recv: Receivers, wi: np.ndarray, glossy: bool):
    """((N, 3) f |cos|, (N,) the BSDF's sampling pdf) at the receivers for world directions wi, 0
    outside the lit side."""
    if glossy:
        wi_l = g.to_local(wi, recv.t, recv.b, recv.ns)
        f, pdf = bsdf.evaluate(recv.lobes, recv.wo_local, wi_l, True)
        cos_i = wi_l[:, 2]
    else:
        cos_i = g.dot(wi, recv.ns)
        f, pdf = bsdf.evaluate_diffuse(recv.lobes, recv.wo_local[:, -1], cos_i)
    # Light from the side of wo only (eligible receivers refract nothing): both normals must agree.
    ok = (cos_i > 0) & (g.dot(wi, recv.ng) > 0)
    return np.where(ok[:, None], f, 0).astype(np.float64), np.where(ok, pdf, 0).astype(np.float64)


def evaluate(ctx, recv: Receivers, res: LightReservoirs, want_pdf: bool = False):
    """The samples `res` at receivers `recv` (row for row): (F (N, 3) float64 without visibility,
    p_hat (N,), jterm (N,): cos_y / d^2, 1 where the sample keeps its measure, 0 where it emits
    nothing towards x), and the direction and distance to y (for the visibility ray); want_pdf:
    and the BSDF's pdf of sampling that direction (solid angle)."""
    n = len(res)
    lights = ctx.lights
    kind = res.kind
    xv = recv.xv.astype(np.float64)
    d = res.y - xv
    is_dir = kind == DIRECTION
    d = np.where(is_dir[:, None], res.y, d)
    dist = np.sqrt(g.dot(d, d))
    wi = d / np.where(dist > 0, dist, 1)[:, None]
    dist = np.where(is_dir, np.inf, dist)
    Le = res.Le.astype(np.float64)      # a new array: scaled in place below
    jterm = np.ones(n)
    surf = kind == SURFACE
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        cos_y = -g.dot(wi, res.ny.astype(np.float64))            # > 0: y faces x
        cos_y = np.where(res.tri >= 0, np.abs(cos_y), cos_y)      # emissive triangles emit on both sides
        jterm = np.where(surf, np.where(cos_y > 0, cos_y / (dist * dist), 0.0), jterm)
        Le *= np.where(kind == POINT, 1.0 / (dist * dist), 1.0)[:, None]
    # Only spots and area lights of narrowed spread shape their emission (the others: a constant).
    for e in lights.shaped_entries:
        L = lights.analytic[e]
        rows = np.flatnonzero((res.light == e) & ((kind == SURFACE) | (kind == POINT)))
        if len(rows) == 0:
            continue
        if L.type == "AREA":
            Le[rows] *= L.spread_attenuation(np.maximum(cos_y[rows], 1e-12))[:, None]
        else:
            Le[rows] *= L.spot_mask(-wi[rows])[:, None]
    Le = np.where(np.isfinite(Le) & (kind != NONE)[:, None] & ((~surf) | (cos_y > 0))[:, None], Le, 0.0)
    fcos, bpdf = _fcos(recv, wi.astype(np.float32), ctx.plan.glossy)
    F = fcos * Le
    F = np.where(np.isfinite(F), F, 0.0)
    p = rgb_norm(F[:, 0], F[:, 1], F[:, 2])       # the norm of the RGB contribution, as ReSTIR GI's target
    jterm = np.where(p > 0, jterm, 0.0)
    if want_pdf:
        return F, p, jterm, wi, dist, np.where(kind == POINT, 0.0, bpdf)    # no BSDF ray reaches a delta light
    return F, p, jterm, wi, dist


def _segment_ends(recv: Receivers, res: LightReservoirs, wi, dist):
    """Origins, unit directions and tmax of the visibility rays from receivers to their samples."""
    o = receiver_origins(recv)
    far = res.y.astype(np.float32)
    on_tri = (res.kind == SURFACE) & (res.tri >= 0)
    if on_tri.any():
        # A point on a triangle in the BVH is moved off it towards the receiver (pbrt-v4 SpawnRayTo).
        y32 = far[on_tri]
        err = g.gamma(7) * g.row_max(np.abs(y32))
        ny = res.ny[on_tri]
        toward = g.scale(ny, np.where(g.dot(ny, o[on_tri] - y32) >= 0, 1, -1).astype(np.float32))
        far[on_tri] = g.offset_ray_origin(y32, err, toward, toward)
    seg = far - o
    L = np.sqrt(g.dot(seg, seg))
    one = np.float32(1)
    dirs = g.scale(seg, one / np.where(L > 0, L, one))
    tmax = L * (one - SHADOW_EPSILON)
    is_dir = res.kind == DIRECTION
    dirs = np.where(is_dir[:, None], wi.astype(np.float32), dirs)
    tmax = np.where(is_dir, np.float32(RAY_TMAX), tmax).astype(np.float32)
    return o, dirs, tmax


def visibility(ctx, recv: Receivers, res: LightReservoirs, wi, dist, tracer=None) -> np.ndarray:
    """(N, 3) float64: the fraction of the light of each sample that reaches its receiver (0 / 1, or
    the transmittance of transparent surfaces on the way).  tracer: another frame's (visibility in
    that frame's geometry: 0 / 1 through its ctx.visibility-like occluded())."""
    n = len(res)
    out = np.zeros((n, 3))
    rows = np.flatnonzero(res.kind != NONE)
    if len(rows) == 0:
        return out
    out[rows] = _passing(ctx, *_segment_ends(recv.take(rows, lean=True), res.take(rows), wi[rows], dist[rows]),
                         tracer)
    return out


def _passing(ctx, o, dirs, tmax, tracer=None) -> np.ndarray:
    """(R, 3) float64: the fraction of light passing each visibility segment (visibility)."""
    if tracer is not None:
        return (~tracer.occluded(o, dirs, tmax)).astype(np.float64)[:, None]
    if ctx.plan.alpha:
        return transmittance(ctx, o, dirs, tmax)
    return (~ctx.tracer.occluded(o, dirs, tmax)).astype(np.float64)[:, None]


# -- initial candidates ----------------------------------------------------------------------------
def bsdf_candidate(ctx, r: Receivers, ray: dict) -> tuple:
    """The emitter the pixel's BSDF ray found first, as a candidate (LightReservoirs rows, its BSDF
    pdf, its light-sampling pdf), for the receivers r.  ray: the first direct-light path's BSDF ray
    (rows of r that have one, origin, dir, pdf, hits: what trace_paths records)."""
    n = len(r.xv)
    lights = ctx.lights
    c = LightReservoirs.empty(n)
    p_b, p_l = np.zeros(n), np.zeros(n)
    rows, o, d, pdf, hits = ray["rows"], ray["origin"], ray["dir"], ray["pdf"], ray["hits"]
    if len(rows) == 0:
        return c, p_b, p_l
    t_hit = np.where(hits.hit, hits.t, np.inf).astype(np.float64)
    best = t_hit.copy()
    taken = np.zeros(len(rows), bool)
    xv = np.take(r.xv, rows, axis=0).astype(np.float64)
    nrm = receiver_normals(np.take(r.ns, rows, axis=0), np.take(r.lobes.transmissive(), rows))
    if ctx.plan.analytic_lights and lights.analytic:
        for sub, Le, lpdf, e, t in lights.emitted_analytic(o, d, hits.t, False, where=True, nrm=nrm):
            near = t < np.where(taken[sub], best[sub], np.inf)   # the first light the ray crosses
            sub, Le, lpdf, t = sub[near], Le[near], lpdf[near], t[near]
            L = lights.analytic[e]
            out = rows[sub]
            best[sub], taken[sub] = t, True
            c.light[out], c.tri[out] = e, -1
            if L.type == "SUN":
                c.kind[out] = DIRECTION
                c.y[out] = d[sub].astype(np.float64)
                c.Le[out] = L.radiance
            else:
                c.kind[out] = SURFACE
                c.y[out] = o[sub].astype(np.float64) + d[sub].astype(np.float64) * t[:, None]
                if L.type == "AREA":
                    c.ny[out], c.Le[out] = L.n, L.radiance
                else:
                    radial = c.y[out] - L.pos
                    c.ny[out] = radial / np.maximum(np.linalg.norm(radial, axis=1), 1e-300)[:, None]
                    c.Le[out] = L.radiance
            p_l[out], p_b[out] = lpdf, pdf[sub]
    if ctx.plan.emitter_sampling:
        em_rows = np.flatnonzero(hits.hit & ~taken)
        if len(em_rows):
            em = shading.emission(ctx, hits.tri[em_rows], hits.u[em_rows], hits.v[em_rows])
            lit = em_rows[g.row_max(em) > 0]
            em = em[g.row_max(em) > 0]
            if len(lit):
                surf = ctx.tracer.surface(hits, lit)
                out = rows[lit]
                c.kind[out], c.light[out], c.tri[out] = SURFACE, lights.emitter_group, surf.tri
                mask = np.zeros(n, bool)
                mask[out] = True
                full_tri, fb1, fb2 = (np.zeros(n, np.int32), np.zeros(n, np.float32), np.zeros(n, np.float32))
                full_tri[out], fb1[out], fb2[out] = surf.tri, hits.u[lit], hits.v[lit]
                _set_triangle(ctx, c, mask, full_tri, fb1, fb2)
                c.y[out] = surf.p.astype(np.float64)
                c.ny[out], c.Le[out] = surf.ng, em
                p_l[out] = lights.emitter_pdf(surf.tri, xv[lit], surf.p, surf.ng, nrm[lit])
                p_b[out] = pdf[lit]
                taken[lit] = True
    if ctx.plan.world_lighting and lights.world is not None:
        miss = np.flatnonzero(~hits.hit & ~taken)
        out = rows[miss]
        c.kind[out], c.light[out], c.tri[out] = DIRECTION, lights.world_entry, -1
        c.y[out] = d[miss].astype(np.float64)
        c.Le[out] = lights.world
        p_l[out], p_b[out] = lights.world_pdf(), pdf[miss]
    return c, p_b, p_l


def initial_reservoirs(ctx, recv: Receivers, keys: np.ndarray, candidates: int, chain: int,
                       light_u0=None, bsdf_ray=None) -> LightReservoirs:
    """RIS over `candidates` light samples per receiver and, given the pixel's BSDF ray (bsdf_ray,
    see bsdf_candidate), the emitter it found (Bitterli et al. Alg. 1-2 with two source pdfs, by
    the balance heuristic): w_j = p_hat(y_j) V(y_j) / (M_L p_L(y_j) + M_B p_B(y_j)), one chosen by
    its weight, W = sum(w) / p_hat(y).  M = 1 per pixel and frame (the confidence of one fresh
    reservoir).  light_u0: one (N,) light choice per candidate, stratified over the pixel's chains
    (rng.stratum), or None."""
    n = len(recv.xv)
    out = LightReservoirs.empty(n)
    rows = np.flatnonzero(recv.valid)
    if len(rows) == 0 or ctx.lights.empty:
        return out
    r = recv.take(rows, lean=not ctx.plan.glossy)
    lights = ctx.lights
    xv = r.xv.astype(np.float64)
    nrm = receiver_normals(r.ns, r.lobes.transmissive())
    cand, w, seg = [], [], []     # seg: each candidate's direction and distance from x_v
    m_b = 0.0
    if bsdf_ray is not None:
        # Rows of the BSDF ray, renumbered to the receivers taken here (r).
        where = np.full(n, -1)
        where[rows] = np.arange(len(rows))
        keep = where[bsdf_ray["rows"]] >= 0
        ray = {k: (v[keep] if k != "hits" else v) for k, v in bsdf_ray.items()}
        ray["rows"] = where[bsdf_ray["rows"]][keep]
        h = bsdf_ray["hits"]
        ray["hits"] = type(h)(h.tri[keep], h.t[keep], h.u[keep], h.v[keep])
        c, p_b, p_l = bsdf_candidate(ctx, r, ray)
        F, p, jt, wi_c, d_c = evaluate(ctx, r, c)
        den = candidates * p_l + p_b
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            wj = np.where((den > 0) & (p > 0) & (p_b > 0), p / den, 0.0)
        c.p_hat[:], c.jterm[:] = p, jt
        cand.append(c)
        seg.append((wi_c, d_c))
        w.append(np.where(np.isfinite(wj), wj, 0.0))
        m_b = 1.0
    for j in range(candidates):
        u = rng_mod.uniform(keys[rows], "di_candidate", chain * 64 + j, 3)
        if light_u0 is not None:
            u[:, 0] = light_u0[j][rows]
        ls = lights.sample(r.xv, u, nrm)
        c = LightReservoirs.empty(len(rows))
        c.light[:] = ls.light
        c.tri[:] = ls.tri
        finite = np.isfinite(ls.dist)
        c.kind[:] = np.where(ls.pdf > 0, np.where(~finite, DIRECTION, np.where(ls.delta, POINT, SURFACE)), NONE)
        c.y[:] = np.where(finite[:, None], xv + ls.wi.astype(np.float64) * np.where(finite, ls.dist, 0)[:, None],
                          ls.wi.astype(np.float64))
        on_tri = ls.tri >= 0
        c.y[on_tri] = ls.point[on_tri]
        _set_triangle(ctx, c, on_tri, ls.tri, ls.b1, ls.b2)
        c.Le[:] = ls.Le
        _fill_light_fields(lights, c, xv, ls)
        F, p, jt, wi_c, d_c, p_b = evaluate(ctx, r, c, want_pdf=True)
        p_b = np.where(ls.delta, 0.0, p_b)          # no BSDF ray finds a delta light
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            wj = np.where((ls.pdf > 0) & (p > 0), p / (candidates * ls.pdf.astype(np.float64) + m_b * p_b), 0.0)
        wj = np.where(np.isfinite(wj), wj, 0.0)
        c.p_hat[:], c.jterm[:] = p, jt
        cand.append(c)
        seg.append((wi_c, d_c))
        w.append(wj)
    # Visibility in the target (every candidate's ray in one query): a hidden candidate gets weight
    # 0, so a pixel in a light's shadow resamples among the lights it sees instead of choosing the
    # hidden bright one and losing its light to the test after the choice.  Every reservoir then
    # holds a sample its pixel sees (Bitterli et al.'s visibility reuse, Sec. 6.1, done before the
    # choice): neighbours reuse only lit samples, and the pairwise MIS weights of reuse use
    # visibility-tested targets throughout.
    _test_candidates(ctx, r, cand, seg, w)
    u = rng_mod.uniform(keys[rows], "di_select", chain, 1)[:, 0].astype(np.float64)
    idx, wsum = select_clean(w, u)
    chosen = LightReservoirs.empty(len(rows))
    for j, c in enumerate(cand):
        sel = np.flatnonzero(idx == j)
        chosen.put(sel, c.take(sel))
    W = contribution_weight(wsum, chosen.p_hat)
    chosen.kind[~(W > 0)] = NONE
    chosen.W = W
    chosen.M = np.ones(len(rows))
    out.put(rows, chosen)
    return out


def _test_candidates(ctx, r: Receivers, cand: list, seg: list, w: list):
    """Zero the RIS weight w_j and target p_hat_j of every candidate j hidden from its receiver r
    (seg: each candidate's direction and distance from x_v), in one ray query."""
    parts = []
    for j, (c, (wi, dist), wj) in enumerate(zip(cand, seg, w)):
        live = np.flatnonzero(wj > 0)
        if len(live):
            parts.append((j, live, _segment_ends(r.take(live, lean=True), c.take(live), wi[live], dist[live])))
    if not parts:
        return
    # Through transparent surfaces a candidate counts as seen where some of its light passes.
    seen = _passing(ctx, *(np.concatenate([p[2][i] for p in parts]) for i in range(3))).max(axis=1) > 0
    at = 0
    for j, live, _ends in parts:
        sj = seen[at:at + len(live)]
        at += len(live)
        w[j][live] *= sj
        cand[j].p_hat[live] *= sj


def _set_triangle(ctx, c: LightReservoirs, rows, tri, b1, b2):
    """The instance, primitive and barycentrics of samples on emissive triangles (rows: a mask)."""
    if not np.any(rows):
        return
    t = tri[rows]
    c.inst[rows] = np.take(ctx.geom.instance, t)
    c.prim[rows] = np.take(ctx.geom.primitive, t)
    c.b1[rows], c.b2[rows] = b1[rows], b2[rows]


def stored_radiance(L) -> np.ndarray:
    """What a sample on analytic light L keeps as Le (3,): the radiance before its direction-dependent
    factors -- radiance for area, sphere and sun-disc lights, irradiance for a delta sun, intensity
    for a point or spot."""
    if L.type == "AREA":
        return np.asarray(L.radiance, np.float64)
    if L.type == "SUN":
        return np.asarray(L.radiance if L.half > DELTA_HALF_ANGLE else L.irradiance, np.float64)
    return np.asarray(L.radiance if L.radius > 0 else L.intensity, np.float64)


def light_entries(lights) -> tuple:
    """Each analytic light entry's scene-light index (LightSet's `source`) and stored radiance
    (stored_radiance), as the history keeps them for Relight."""
    return (np.array([L.source for L in lights.analytic], np.int64),
            np.array([stored_radiance(L) for L in lights.analytic], np.float64).reshape(-1, 3))


class Relight:
    """Light samples reused across a change of light strength or colour, everything else about the
    lights unchanged (history.lighting_signature without strengths).  A light's radiance is linear
    in its strength and the rest of a sample (point, normal, spread, spot cone) does not depend on it,
    so a previous sample on analytic light entry e is the same point on the same light, with this
    frame's stored radiance; a light switched off leaves its samples nothing.  The other way, for
    the MIS weight of this frame's sample in the previous frame's domain (temporal_reuse), a
    sample's radiance is the previous frame's, zero for a light that was off.  Entry numbers differ
    between the frames when a light switches on or off (LightSet skips lights that are off), so
    entries are matched by their scene light (LightSet's `source`)."""

    def __init__(self, lights, prev_sources: np.ndarray, prev_radiance: np.ndarray):
        cur_sources, self.cur_radiance = light_entries(lights)
        n_prev, n_cur = len(prev_sources), len(cur_sources)
        by_source = {int(src): e for e, src in enumerate(cur_sources)}
        # previous entry -> this frame's (-1: the light is off now); emitter group and world follow
        self.to_current = np.array([by_source.get(int(src), -1) for src in prev_sources] + [n_cur, n_cur + 1],
                                   np.int64)
        prev_by_source = {int(src): e for e, src in enumerate(prev_sources)}
        # this frame's entry -> the previous frame's radiance (zero: off then)
        self.prev_radiance = np.zeros((n_cur, 3))
        for e, src in enumerate(cur_sources):
            if int(src) in prev_by_source:
                self.prev_radiance[e] = prev_radiance[prev_by_source[int(src)]]
        self.n_prev, self.n_cur = n_prev, n_cur

    def previous_to_current(self, R: LightReservoirs) -> LightReservoirs:
        """Previous samples (entry numbers of the previous frame) as this frame's."""
        R = R.copy()
        has = (R.kind != NONE) & (R.light >= 0) & (R.light <= self.n_prev + 1)
        e = np.where(has, R.light, 0)
        R.light = np.where(has, self.to_current[e], R.light).astype(np.int32)
        analytic = has & (e < self.n_prev)
        gone = analytic & (R.light < 0)
        R.kind[gone] = NONE
        live = np.flatnonzero(analytic & ~gone)
        R.Le[live] = self.cur_radiance[R.light[live]]
        return R

    def in_previous(self, C: LightReservoirs) -> LightReservoirs:
        """This frame's samples with the radiance their lights had in the previous frame."""
        C = C.copy()
        live = np.flatnonzero((C.kind != NONE) & (C.light >= 0) & (C.light < self.n_cur))
        C.Le[live] = self.prev_radiance[C.light[live]]
        return C


def _fill_light_fields(lights, c: LightReservoirs, xv, ls):
    """Per-light fields of fresh candidates: the emitting normal and the radiance before its
    direction-dependent factors (spread, spot cone, one-sidedness, 1/d^2), which evaluate applies."""
    for e in np.unique(c.light[c.kind != NONE]).tolist():
        rows = np.flatnonzero((c.light == e) & (c.kind != NONE))
        if e == lights.emitter_group:
            c.ny[rows] = np.take(lights.geom.ng, c.tri[rows], axis=0)
            continue
        if e == lights.world_entry:
            continue
        L = lights.analytic[e]
        c.Le[rows] = stored_radiance(L)
        if L.type == "AREA":
            c.ny[rows] = L.n
        elif L.type != "SUN" and L.radius > 0:
            nrm = c.y[rows] - L.pos
            c.ny[rows] = nrm / np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)[:, None]
        elif L.type != "SUN":
            c.y[rows] = L.pos


# -- temporal reuse -----------------------------------------------------------------------------
def _repose(res: LightReservoirs, src_geom, dst_geom, inst_map):
    """Samples moved from one frame's geometry to another's: points on emissive triangles follow
    their (instance, primitive, barycentrics); others stay.  Returns (samples, movable (N,) bool,
    area ratio dst / src of the triangle: the change of the area measure)."""
    out = res.copy()
    n = len(res)
    on_tri = (res.kind == SURFACE) & (res.tri >= 0)
    ratio = np.ones(n)
    movable = res.kind != NONE
    if on_tri.any():
        rows = np.flatnonzero(on_tri)
        dinst = np.where(res.inst[rows] >= 0, inst_map[np.maximum(res.inst[rows], 0)], -1)
        dtri = dst_geom.flat_index(dinst, res.prim[rows])
        stri = src_geom.flat_index(res.inst[rows], res.prim[rows])
        ok = (dtri >= 0) & (stri >= 0)
        movable[rows[~ok]] = False
        good = rows[ok]
        dt, st = dtri[ok], stri[ok]
        out.y[good] = barycentric_point(dst_geom, dt, res.b1[good], res.b2[good])[0].astype(np.float64)
        out.ny[good] = np.take(dst_geom.ng, dt, axis=0)
        out.tri[good], out.inst[good] = dt, dinst[ok]
        ratio[good] = dst_geom.area[dt] / np.maximum(src_geom.area[st], 1e-300)
    return out, movable, ratio


def temporal_reuse(ctx, gbuf, canon: LightReservoirs, active: np.ndarray, hist, chain_prev, maps,
                   keys: np.ndarray, relight: "Relight | None" = None) -> tuple:
    """The previous frame's light sample of each pixel's visible point (temporal_reuse.previous_pixels)
    combined with the fresh one by pairwise MIS (unbiased: the canonical sample's target in the
    previous frame, visibility in its own geometry) or 1/M, the previous confidence capped at
    restir_m_cap.  The lights must be those of the previous frame (the caller checks the lighting
    signature), or differ in strength only: then relight (Relight) gives each side the radiance of
    its frame.  Points on emissive triangles follow moving objects, with the change of area in the
    Jacobian.  Returns (reservoirs, how many pixels took the previous sample)."""
    s = ctx.settings
    out = canon.copy()
    prev = chain_prev.direct
    if prev is None:
        return out, 0
    rows, pp = previous_pixels(ctx, gbuf, hist, chain_prev, maps)
    keep = active[rows] & (prev.M[pp] > 0)
    rows, pp = rows[keep], pp[keep]
    if len(rows) == 0:
        return out, 0
    c2p, p2c = maps
    glossy = ctx.plan.glossy
    recv_q = gbuf.recv.take(rows, lean=not glossy)
    recv_p = chain_prev.gbuf.recv.take(pp, lean=not glossy)
    R, movable, ratio = _repose(prev.take(pp), hist.geom, ctx.geom, p2c)
    if relight is not None:
        R = relight.previous_to_current(R)
    _F, p_q, term_q, wi_q, d_q = evaluate(ctx, recv_q, R)
    J_t = np.where(R.kind == SURFACE, jacobian_from_terms(term_q, R.jterm) * ratio, 1.0)
    ok_t = movable & (R.W > 0) & np.where(R.kind == SURFACE, jacobian_ok(J_t), True)
    p_q *= ok_t
    C = canon.take(rows)
    p_t_yc = np.zeros(len(rows))
    if s.restir_unbiased:
        Cp, movable_c, ratio_c = _repose(C, ctx.geom, hist.geom, c2p)
        if relight is not None:
            Cp = relight.in_previous(Cp)
        _Fc, pc, term_cp, wi_c, d_c = evaluate(ctx, recv_p, Cp)
        J_c = np.where(C.kind == SURFACE, jacobian_from_terms(term_cp, C.jterm) * ratio_c, 1.0)
        pc *= movable_c & np.where(C.kind == SURFACE, jacobian_ok(J_c), True)
        v = np.flatnonzero(pc > 0)
        if len(v):
            prev_tracer = hist.tracer
            pc[v] *= visibility(ctx, recv_p.take(v, lean=True), Cp.take(v), wi_c[v], d_c[v],
                                tracer=prev_tracer).max(axis=1) > 0
        p_t_yc = pc * J_c
    u = rng_mod.uniform(keys[rows], "di_select", 2048, 1)[:, 0].astype(np.float64)
    c_t = np.minimum(R.M, s.restir_m_cap)
    choice, W, M, p_sel, _w = combine(C.M, C.p_hat, C.W, [c_t], [p_q], [R.W], [J_t * ok_t], [R.p_hat],
                                      [p_t_yc], u, s.restir_unbiased)
    took = np.flatnonzero(choice == 0)
    if s.restir_unbiased and len(took):
        seen = visibility(ctx, recv_q.take(took, lean=True), R.take(took), wi_q[took], d_q[took]).max(axis=1) > 0
        W[took] *= seen
        p_sel[took] *= seen
        reused = int(seen.sum())
    else:
        reused = len(took)
    new = C.copy()
    new.put(took, R.take(took))
    new.jterm[took] = term_q[took]
    new.W, new.M, new.p_hat = W, np.minimum(M, s.restir_m_cap), p_sel
    new.kind[~(W > 0)] = NONE
    out.put(rows, new)
    return out, reused


# -- spatial reuse ------------------------------------------------------------------------------
def spatial_reuse(ctx, gbuf, res: LightReservoirs, active: np.ndarray, keys: np.ndarray, radius: float,
                  pass_index: int) -> LightReservoirs:
    """One spatial pass (ReSTIR GI's spatial_pass with light samples): k neighbours within `radius`
    pixels that pass gbuffer.similar and are active, their samples shifted to this pixel with the
    solid-angle Jacobian (rejected outside [1/10, 10]), combined by pairwise MIS with visibility
    (unbiased mode, as ReSTIR GI's spatial_pass: the chosen neighbour sample is tested from here) or
    1/M without rays (biased)."""
    s = ctx.settings
    k = s.restir_neighbours
    out = res.copy()
    rows = np.flatnonzero(active)
    if k == 0 or len(rows) == 0:
        return out
    W_, H_ = s.width, s.height
    n = len(rows)
    px, py = rows % W_, rows // W_
    glossy = ctx.plan.glossy
    recv_q = gbuf.recv.take(rows, lean=not glossy)
    nb = []
    for j in range(k):
        u = rng_mod.uniform(keys[rows], "di_neighbours", pass_index * 64 + j, 2)
        r = radius * np.sqrt(u[:, 0])
        ang = 2 * np.pi * u[:, 1]
        qx = np.clip(np.rint(px + r * np.cos(ang)), 0, W_ - 1).astype(np.int64)
        qy = np.clip(np.rint(py + r * np.sin(ang)), 0, H_ - 1).astype(np.int64)
        q = qy * W_ + qx
        nb.append(np.where(q != rows, q, -1))
    ng_q, mat_q, dq = np.take(gbuf.recv.ng, rows, axis=0), np.take(gbuf.recv.material, rows), np.take(gbuf.depth, rows)
    own = res.take(rows)
    unbiased = s.restir_unbiased
    cols = {name: [np.zeros(n) for _ in range(k)] for name in ("c_i", "p_q_yi", "W_i", "J_i", "p_i_own", "p_i_yc")}
    for j in range(k):
        src_all = np.maximum(nb[j], 0)
        live = np.flatnonzero((nb[j] >= 0) & np.take(active, src_all) & similar(
            np.take(gbuf.recv.ng, src_all, axis=0), np.take(gbuf.depth, src_all), np.take(gbuf.recv.material, src_all),
            ng_q, dq, mat_q))
        if len(live) == 0:
            continue
        src = nb[j][live]
        smp = res.take(src)
        rq = recv_q.take(live, lean=not glossy)
        _F, p, term, _wi, _d = evaluate(ctx, rq, smp)
        J = np.where(smp.kind == SURFACE, jacobian_from_terms(term, smp.jterm), 1.0)
        okj = (smp.kind != NONE) & (smp.W > 0) & np.where(smp.kind == SURFACE, jacobian_ok(J), True)
        cols["c_i"][j][live] = smp.M
        cols["p_q_yi"][j][live] = p * okj
        cols["W_i"][j][live] = smp.W
        cols["J_i"][j][live] = J * okj
        cols["p_i_own"][j][live] = smp.p_hat
        if unbiased:
            # The canonical sample shifted to the neighbour, for its MIS weight, with visibility:
            # every pixel's target includes it (visibility reuse in initial_reservoirs).
            rn = gbuf.recv.take(src, lean=not glossy)
            mine = own.take(live)
            _Fc, pc, term_c, wi_c, d_c = evaluate(ctx, rn, mine)
            Jc = np.where(mine.kind == SURFACE, jacobian_from_terms(term_c, mine.jterm), 1.0)
            pc *= (mine.kind != NONE) & np.where(mine.kind == SURFACE, jacobian_ok(Jc), True)
            v = np.flatnonzero(pc > 0)
            if len(v):
                pc[v] *= visibility(ctx, rn.take(v, lean=True), mine.take(v), wi_c[v], d_c[v]).max(axis=1) > 0
            cols["p_i_yc"][j][live] = pc * Jc
    u = rng_mod.uniform(keys[rows], "di_select", 1024 + pass_index, 1)[:, 0].astype(np.float64)
    choice, W, M, p_sel, _w = combine(own.M, own.p_hat, own.W, *(cols[nm] for nm in
                                      ("c_i", "p_q_yi", "W_i", "J_i", "p_i_own", "p_i_yc")), u, unbiased)
    took = np.flatnonzero(choice >= 0)
    src = pick(nb, choice)[took]
    new = own.copy()
    if len(took):
        moved = res.take(src)
        _F, _p, term_t, wi_t, d_t = evaluate(ctx, recv_q.take(took, lean=not glossy), moved)
        if unbiased:
            # Resampled without visibility, the chosen neighbour sample is tested from here (as
            # ReSTIR GI's spatial pass): the stored target then includes visibility.
            seen = visibility(ctx, recv_q.take(took, lean=True), moved, wi_t, d_t).max(axis=1) > 0
            W[took] *= seen
            p_sel[took] *= seen
        new.put(took, moved)
        new.jterm[took] = term_t
    new.W, new.M, new.p_hat = W, np.minimum(M, DI_M_CAP), p_sel
    new.kind[~(W > 0)] = NONE
    out.put(rows, new)
    return out


def shade(ctx, gbuf, res: LightReservoirs, active: np.ndarray, tested: bool = False) -> np.ndarray:
    """(N, 3) float64: F(x_v, y) V W at the active pixels (a final visibility ray for each).

    tested: every held sample passed a visibility test from its own receiver in this frame's
    geometry, so V = 1 wherever W > 0 and no ray is cast.  That holds in unbiased mode: the initial
    RIS tests the chosen candidate, temporal and spatial reuse test the sample they move here, and a
    failed test sets W = 0.  Not with transparent surfaces (V is their transmittance, the tests
    keep only whether it is > 0), nor in biased mode (reuse casts no rays)."""
    n = len(res)
    out = np.zeros((n, 3))
    rows = np.flatnonzero(active & (res.kind != NONE) & (res.W > 0))
    if len(rows) == 0:
        return out
    recv = gbuf.recv.take(rows, lean=not ctx.plan.glossy)
    smp = res.take(rows)
    F, _p, _t, wi, dist = evaluate(ctx, recv, smp)
    if tested and not ctx.plan.alpha:
        out[rows] = F * smp.W[:, None]
    else:
        out[rows] = F * visibility(ctx, recv, smp, wi, dist) * smp.W[:, None]
    return np.where(np.isfinite(out), out, 0.0)
