"""Unidirectional path tracer: NEE + MIS (power heuristic) at every vertex, Russian roulette.

Wavefront style: each bounce is one vectorised stage over all live paths.  Bounce counting follows
Cycles' ``max_bounces``: with N bounces, next-event estimation runs at surface vertices x_0..x_N and
BSDF-sampled rays from those vertices still collect emission at the surface they hit (so
``max_bounces = 0`` is direct lighting only).  The result of this module is also the "reuse off"
baseline that ReSTIR GI must reproduce.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import bsdf
from . import geometry as g
from . import rng as rng_mod
from . import shading
from .shading import shading_frame
from . import denoising
from . import transparency
from .camera import Rays, sample_rays, sample_rays_at
from .lights import receiver_normals
from .parallel import concat, rows_of
from .path_record import PathRecord
from .tracer import RAY_TMAX, SHADOW_EPSILON, Hits, Surface

DELTA_PDF = 1e18     # the BSDF pdf after a singular lobe (MIS weight 1 for the emission it finds)
RR_START_BOUNCE = 3  # Russian roulette from the 4th surface on, as in Cycles' default min bounces
NEE_ONLY_MIN_ROUGHNESS = 0.5  # nee_only keeps the BSDF ray on smoother specular lobes


def nee_alone_suffices(lobes) -> np.ndarray:
    """Shading points whose direct light a light sample alone estimates well: no specular lobe, or a rough one."""
    return lobes.roughness_at_least(NEE_ONLY_MIN_ROUGHNESS)


def power_heuristic(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Veach's power heuristic a^2 / (a^2 + b^2) with the convention w = 1 when b = 0."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    a2 = a * a
    den = a2 + b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(den > 0, a2 / np.where(den > 0, den, 1), 1.0)
    return np.where(np.isfinite(w), w, 0.0)


@dataclass
class SampleResult:
    radiance: np.ndarray   # (N, 3) float64
    alpha: np.ndarray      # (N,) float32
    depth: np.ndarray      # (N,) float32 (inf on miss)
    normal: np.ndarray     # (N, 3) float32
    nonfinite: int

    @classmethod
    def concat(cls, parts: list) -> "SampleResult":
        """Join the results of consecutive pixel ranges."""
        return cls(*(np.concatenate([getattr(p, k) for p in parts]) for k in ("radiance", "alpha", "depth", "normal")),
                   sum(p.nonfinite for p in parts))


class Accumulator:
    """Adds per-path contributions into per-pixel float64 radiance, zeroing and counting non-finite
    ones, and clamping them as Cycles' Clamp Direct / Indirect do (film_clamp_light: a contribution
    whose summed RGB exceeds the limit is scaled down to it)."""

    def __init__(self, n: int, clamp_direct: float = 0.0, clamp_indirect: float = 0.0):
        self.L = np.zeros((n, 3), np.float64)
        self.nonfinite = 0
        # Cycles scales the user's limits by 3 for its sum over RGB (scene/integrator.cpp).
        self.limits = (3 * clamp_direct or np.inf, 3 * clamp_indirect or np.inf)
        self.limit = np.inf

    def at_bounce(self, bounce: int):
        """Clamp what follows as light of this bounce (Cycles: 0 and below are direct light)."""
        self.limit = self.limits[bounce > 0]

    def add(self, pix: np.ndarray, contrib: np.ndarray):
        """L[pix] += contrib.  pix never repeats within one call: each live path is one row."""
        c = np.asarray(contrib, np.float64)
        total = c[:, 0] + c[:, 1] + c[:, 2]
        bad = ~np.isfinite(total)   # any non-finite component makes the sum one
        if bad.any():
            self.nonfinite += int(bad.sum())
            c = np.where(bad[:, None], 0.0, c)
        if self.limit < np.inf:
            s = np.abs(c).sum(axis=1)
            c = c * np.where(s > self.limit, self.limit / np.where(s > 0, s, 1), 1.0)[:, None]
        self.L[pix] += c


def next_event(ctx, surf: Surface, lobes, ng, ns, t, b, wo_l, beta, u, acc: Accumulator, pix, path=None,
               vertex: int = 0, mis=True, passes=None, nrm=None):
    """One light sample at each surface point, with MIS against the BSDF (power heuristic); adds to acc.
    path (a PathRecord of the rows pix) receives the shadow rays as vertex `vertex`'s.  mis (bool or
    per row) False: the light sample is the only estimator of direct light there (no BSDF ray follows).
    passes: the transparent bounces of each path so far (its shadow ray may pass the rest).  nrm: the
    light tree's receiver normals (lights.receiver_normals)."""
    lights = ctx.lights
    ls = lights.sample(surf.p, u, nrm)
    if ctx.plan.glossy:
        wi_l = g.to_local(ls.wi, t, b, ns)
        f, bpdf = bsdf.evaluate(lobes, wo_l, wi_l, True)
        cos_i = wi_l[:, 2]
    else:   # Lambertian only: cosines, no local frame (wo_l may be just (N, 1) with the cosine of wo)
        cos_i = g.dot(ls.wi, ns)
        f, bpdf = bsdf.evaluate_diffuse(lobes, wo_l[:, -1], cos_i)
    # f is Cycles' eval (BSDF times |cos|).  Light from the side of wo, or through a refracting
    # surface from the other side: the geometric and the shading normal must agree on which.
    above = g.dot(ls.wi, ng) > 0
    valid = (ls.pdf > 0) & (above == (cos_i > 0)) & (cos_i != 0)
    w = np.where(ls.delta | ~np.asarray(mis), 1.0, power_heuristic(ls.pdf.astype(np.float64), bpdf))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        scale = np.where(valid, w / np.where(valid, ls.pdf, 1), 0)
    contrib = g.scale(beta * f * ls.Le, scale.astype(np.float32))
    live = np.flatnonzero(g.row_max(contrib) > 0)
    if len(live) == 0:
        return
    wi = np.take(ls.wi, live, axis=0)
    o = surf.spawn_rows(live, wi)
    dist = ls.dist[live]
    if path is not None:
        path.shadow(vertex, pix[live], np.take(surf.p, live, axis=0), wi, dist)
    tmax = np.where(np.isfinite(dist), dist * (1 - SHADOW_EPSILON), RAY_TMAX).astype(np.float32)
    on_surface = np.flatnonzero(ls.tri[live] >= 0)
    if len(on_surface):
        # pbrt-v4 SpawnRayTo: a point on an emissive triangle is offset too, towards the shading
        # point, and the segment runs between the two offset ends.
        rows = live[on_surface]
        pt_l, o_s = np.take(ls.point, rows, axis=0), np.take(o, on_surface, axis=0)
        q = g.offset_ray_origin(pt_l, ls.point_error[rows], np.take(ctx.geom.ng, ls.tri[rows], axis=0),
                                (o_s - pt_l).astype(np.float32))
        seg = q - o_s      # float32: the difference of two float32 points is correctly rounded
        seg_len = np.sqrt(g.dot(seg, seg))
        wi = wi.copy()
        one = np.float32(1)
        wi[on_surface] = g.scale(seg, one / np.where(seg_len > 0, seg_len, one))
        tmax[on_surface] = seg_len * (one - SHADOW_EPSILON)
    if ctx.plan.alpha:     # shadow rays through transparent surfaces
        used = None if passes is None else passes[live]
        acc.add(pix[live], np.take(contrib, live, axis=0) * transparency.transmittance(ctx, o, wi, tmax, used))
        return
    blocked = ctx.tracer.occluded(o, wi, tmax)
    keep = live[~blocked]
    acc.add(pix[keep], np.take(contrib, keep, axis=0))


def trace_paths(ctx, rays, keys: np.ndarray, first_bounce: int = 0, first_hits=None, prev_pdf=None,
                prev_p=None, prev_n=None, skip_first_emission: bool = False, want_aovs: bool = True,
                max_bounces: int | None = None, record: dict | None = None,
                light_u0: np.ndarray | None = None, path=None, nee_only: bool = False,
                first_u: dict | None = None, skip_first_nee=None) -> SampleResult:
    """Trace one path per ray and return per-ray radiance (and first-hit AOVs).

    keys: one random key per ray (rng.path_keys).  A path suffix starts with first_bounce > 0:
    the rays then leave surface vertex x_{first_bounce - 1}, first_hits may hold their already-traced
    hits, prev_pdf / prev_p / prev_n the BSDF pdf, position and light-tree normal at that vertex (for
    MIS at emitter hits), and
    skip_first_emission drops the emission of the first surface reached (ReSTIR GI counts it as direct
    light of x_v instead).  max_bounces overrides the setting; record (a dict) receives the first
    vertex's hits and the continuing rays (ReSTIR GI's initial candidates come from there).
    light_u0: the light-choice number of the first vertex's light sample (one per ray), when the
    caller stratifies it across a pixel's samples (rng.stratum); the light choice is most of the
    direct-light noise where lights differ a lot in power (sun + a lamp).
    first_u: {"light_sample" / "bsdf": (N, 2)}: the 2D numbers of the first vertex's light sample
    position and BSDF direction, when the caller stratifies them across a pixel's samples
    (rng.stratified_2d).
    skip_first_nee(lobes, points) -> (R,) bool: the camera ray's first vertices that take no light
    sample (ReSTIR DI estimates their direct light instead, restir_gi.direct_light_reuse); record
    receives them as "nee_skipped" (rows).  Their BSDF ray and its emission are traced as usual.
    path: a path_record.PathRecord of max_bounces + 2 - first_bounce vertices, filled with each
    path's vertices and shadow rays (the temporal pass skips replays that cannot differ).
    nee_only (with max_bounces = 0): direct light from the light sample alone, without MIS and
    without the BSDF ray, on diffuse and rough surfaces (nee_alone_suffices).  Unbiased because
    every emitter a BSDF ray can reach is also one the light sampler can pick (emissive triangles
    on both sides, area lamps, the world); it saves the BSDF ray on the extra direct-light paths of
    ReSTIR GI, which need no continuing ray.
    """
    n = len(rays.origin)
    o, d = rays.origin, rays.dir
    tmax = rays.tmax
    acc = Accumulator(n, ctx.settings.clamp_direct, ctx.settings.clamp_indirect)
    pix = np.arange(n)
    beta = np.ones((n, 3), np.float32)
    alpha = np.ones(n, np.float32)
    depth_aov = np.full(n, np.inf, np.float32)
    normal_aov = np.zeros((n, 3), np.float32)
    plan = ctx.plan
    max_b = ctx.settings.max_bounces if max_bounces is None else max_bounces
    lights = ctx.lights
    nee_only = nee_only and max_b == 0 and plan.next_event and not lights.empty
    passes = np.zeros(n, np.int32)    # transparent bounces of each path
    crossings = np.zeros(n, np.int32)  # transmission bounces (refractions) of each path
    max_t = ctx.settings.transmission_bounces
    after_diffuse = np.zeros(n, bool)    # the last bounce was diffuse (Cycles' caustics switches)
    min_pdf = np.full(n, np.inf)         # the smallest BSDF pdf on the way (Cycles' Filter Glossy)
    blur_scale = 1 / ctx.settings.filter_glossy if ctx.settings.filter_glossy > 0 else 0.0
    for depth in range(first_bounce, max_b + 2):
        camera = depth == 0
        acc.at_bounce(depth - 1)     # emission found here: light of the bounce that led here
        first = depth == first_bounce
        given = first and first_hits is not None
        hits = first_hits if given else ctx.tracer.intersect(o, d, tmax)
        t_from = stop_weight = None
        if plan.alpha and not given:
            def on_pass(rows, cur, t0, camera=camera):
                """Emission of a surface the path passes, and of the lights before it."""
                if plan.analytic_lights and lights.analytic:
                    for r2, Le, lpdf in lights.emitted_analytic(np.take(o, rows, axis=0), np.take(d, rows, axis=0),
                                                                cur.t[rows], camera, t0[rows],
                                                                nrm=None if camera else g.take_rows(prev_n, rows)):
                        rr = rows[r2]
                        w = np.ones(len(rr)) if camera else power_heuristic(prev_pdf[rr], lpdf)
                        acc.add(pix[rr], beta[rr] * Le * w[:, None])
                em_p = shading.emission(ctx, cur.tri[rows], cur.u[rows], cur.v[rows])
                er = np.flatnonzero(g.row_max(em_p) > 0)
                if len(er) == 0:
                    return
                rr = rows[er]
                if camera:
                    w = np.ones(len(rr))
                elif plan.emitter_sampling:
                    se = Surface.at(ctx.geom, cur.tri[rr], cur.u[rr], cur.v[rr])
                    w = power_heuristic(prev_pdf[rr], lights.emitter_pdf(se.tri, prev_p[rr], se.p, se.ng,
                                                                         g.take_rows(prev_n, rr)))
                else:
                    w = power_heuristic(prev_pdf[rr], np.zeros(len(rr)))
                acc.add(pix[rr], g.scale(np.take(beta, rr, axis=0) * np.take(em_p, er, axis=0), w))
            hits, t_from, choice, pass_weight, stop_weight = transparency.pass_surfaces(
                ctx, o, d, tmax, hits, beta, keys, depth, passes, on_pass)
            if record is not None and first and camera:
                record["prefix"] = pass_weight      # the camera ray's weight at x_v
            if record is not None and depth == first_bounce + 1:
                record["next_choice"], record["next_weight"] = choice, pass_weight
        if first and skip_first_emission:
            pass
        elif plan.analytic_lights and lights.analytic:
            for rows, Le, lpdf in lights.emitted_analytic(o, d, hits.t, camera, t_from,
                                                          nrm=None if camera else prev_n):
                w = np.ones(len(rows)) if camera else power_heuristic(prev_pdf[rows], lpdf)
                acc.add(pix[rows], beta[rows] * Le * w[:, None])
        miss = np.flatnonzero(~hits.hit)
        if len(miss):
            if camera and ctx.settings.film_transparent:
                # Cycles: alpha = 1 - the weight that reached the background through transparent surfaces.
                alpha[miss] = np.clip(1 - np.take(beta, miss, axis=0).mean(axis=1), 0, 1)
            elif plan.world_lighting and lights.world is not None and not (first and skip_first_emission):
                w = np.ones(len(miss)) if camera else power_heuristic(prev_pdf[miss], lights.world_pdf())
                acc.add(pix[miss], np.take(beta, miss, axis=0) * lights.world[None, :] * w[:, None])
        idx = np.flatnonzero(hits.hit)
        if path is not None and len(miss):
            path.escape(depth - first_bounce, pix[miss], np.take(d, miss, axis=0))
        if record is not None and first:
            record["hits"] = hits
        if record is not None and depth == first_bounce + 1:
            record["next_hits"] = hits
        if len(idx) == 0:
            break
        last = depth == max_b + 1
        tri = hits.tri[idx]
        em = shading.emission(ctx, tri, hits.u[idx], hits.v[idx])
        erows = np.flatnonzero(g.row_max(em) > 0)
        # The last vertex only collects emission: its full surface (error bound, smooth normal,
        # shading frame) is needed only where it continues.
        surf = None if last else shading.surface(ctx, hits, idx, -np.take(d, idx, axis=0))
        if path is not None:
            p_hit = surf.p if surf is not None else (np.take(o, idx, axis=0) + g.scale(np.take(d, idx, axis=0), hits.t[idx]))
            path.vertex(depth - first_bounce, pix[idx], tri, p_hit)
        if len(erows) and not (first and skip_first_emission):
            if camera:
                w = np.ones(len(erows))
            elif plan.emitter_sampling:
                se = surf.take(erows) if surf is not None else ctx.tracer.surface(hits, idx[erows])
                w = power_heuristic(prev_pdf[idx[erows]], lights.emitter_pdf(se.tri, prev_p[idx[erows]], se.p, se.ng,
                                                                             g.take_rows(prev_n, idx[erows])))
            else:
                w = power_heuristic(prev_pdf[idx[erows]], np.zeros(len(erows)))
            acc.add(pix[idx[erows]], g.scale(np.take(beta, idx[erows], axis=0) * np.take(em, erows, axis=0), w))
        if camera and want_aovs:
            depth_aov[idx] = rays.depth(idx, hits.t[idx])
        if last:
            if camera and want_aovs:
                normal_aov[idx] = shading_frame(ctx.tracer.surface(hits, idx), -d[idx])[1]
            break
        if crossings.any():
            # Past the transmission bounce limit a path only collects emission (as past max_bounces).
            within = np.flatnonzero(crossings[idx] <= max_t)
            if len(within) < len(idx):
                idx, surf = idx[within], surf.take(within)
                if len(idx) == 0:
                    break
        wo = -np.take(d, idx, axis=0)
        blur = None
        if blur_scale:
            # Cycles: past a bounce of pdf p, microfacet alphas are at least sqrt(1 - p / F) / 2.
            bp = blur_scale * min_pdf[idx]
            blur = np.where(bp < 1, np.sqrt(np.maximum(1 - bp, 0)) * 0.5, 0.0)
        lob = shading.lobes(ctx, surf, wo, after_diffuse[idx], blur)
        # nee_only: smooth glossy surfaces and points close to an area-sampled emitter keep their BSDF
        # ray (a light sample alone is unbiased there too, but it finds the reflection of a light on a
        # near-mirror only by chance, and next to a large emitter its value varies without bound).
        solo = None if not (first and nee_only) else (
            (np.ones(len(idx), bool) if not plan.glossy else nee_alone_suffices(lob))
            & ~lights.near_area_emitter(surf.p))
        # A light sample alone on Lambertian surfaces needs cosines only, not the tangent frame.
        basis = plan.glossy or solo is None
        ng, ns, t, b = shading_frame(surf, wo, basis)
        if basis:
            lob = lob.with_detail(surf, t, b, ns)
        if camera and want_aovs:
            normal_aov[idx] = ns
        # Continue the live paths from their surface hits.
        pix, beta, keys, passes, crossings = (pix[idx], np.take(beta, idx, axis=0), keys[idx], passes[idx],
                                              crossings[idx])
        min_pdf = min_pdf[idx]
        if stop_weight is not None:      # what scatters at a surface the path did not pass
            beta = g.scale(beta, stop_weight[idx])
        wo_l = g.to_local(wo, t, b, ns) if basis else g.dot(wo, ns)[:, None]
        if record is not None and first and basis:
            record["frame"] = (idx, surf, ng, ns, t, b, wo_l, lob)   # the G-buffer reuses the first vertex's
        if record is not None and first:
            record["first_lobes"] = (idx, lob)   # the rays that reached a first vertex, and its lobes
        if record is not None and camera:
            record["emitted"] = acc.L.copy()     # what the camera ray itself found (ReSTIR DI adds the rest)
        recv_n = receiver_normals(ns, lob.transmissive())
        if plan.next_event and not lights.empty:
            acc.at_bounce(depth)
            u = rng_mod.uniform(keys, "light_sample", depth, 3)
            if first and light_u0 is not None:
                u[:, 0] = light_u0[pix]
            if first and first_u is not None and "light_sample" in first_u:
                u[:, 1:3] = first_u["light_sample"][pix]
            mis = True if solo is None else ~solo
            if first and camera and skip_first_nee is not None:
                skip = skip_first_nee(lob, surf.p)
                if record is not None:
                    record["nee_skipped"] = pix[skip]
                k = np.flatnonzero(~skip)
                if len(k) < len(pix):
                    def tk(a):
                        return None if a is None else np.take(a, k, axis=0)
                    next_event(ctx, surf.take(k), lob.take(k), tk(ng), tk(ns), tk(t), tk(b), tk(wo_l), tk(beta),
                               tk(u), acc, pix[k], path, depth - first_bounce,
                               mis=mis if solo is None else mis[k], passes=passes[k], nrm=tk(recv_n))
                    mis = None
            if mis is not None:
                next_event(ctx, surf, lob, ng, ns, t, b, wo_l, beta, u, acc, pix, path, depth - first_bounce,
                           mis=mis, passes=passes, nrm=recv_n)
        if solo is not None:
            if solo.all():
                break
            # Only the rows that keep their BSDF ray continue (solo ones are done).
            cont = np.flatnonzero(~solo)
            surf, wo, lob = surf.take(cont), np.take(wo, cont, axis=0), lob.take(cont)
            ng, ns = np.take(ng, cont, axis=0), np.take(ns, cont, axis=0)
            recv_n = np.take(recv_n, cont, axis=0)
            pix, beta, keys, passes, crossings = (pix[cont], np.take(beta, cont, axis=0), keys[cont], passes[cont],
                                                  crossings[cont])
            min_pdf = min_pdf[cont]
            if basis:
                t, b, wo_l = np.take(t, cont, axis=0), np.take(b, cont, axis=0), np.take(wo_l, cont, axis=0)
            else:
                t, b = g.orthonormal_basis(ns)
                wo_l = g.to_local(wo, t, b, ns)
            solo = None
        u_bsdf = rng_mod.uniform(keys, "bsdf", depth, 3)
        if first and first_u is not None and "bsdf" in first_u:
            u_bsdf[:, 1:3] = first_u["bsdf"][pix]
        wi_l, f, pdf, delta, transmit, diffuse = bsdf.sample(lob, wo_l, u_bsdf, plan.glossy)
        wi = g.to_world(wi_l, t, b, ns).astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            w = np.where(pdf > 0, 1 / np.where(pdf > 0, pdf, 1), 0).astype(np.float32)
            bsdf_weight = g.scale(f, w)      # value / pdf: what the bounce multiplies the path by
            beta = beta * bsdf_weight
        beta = np.where(np.isfinite(beta), beta, 0).astype(np.float32)
        # A reflection stays on the side of wo, a refraction crosses the surface.
        alive = (pdf > 0) & (g.row_max(beta) > 0) & ((g.dot(wi, ng) > 0) != transmit)
        crossings = crossings + transmit
        if plan.russian_roulette and depth >= RR_START_BOUNCE:
            q = np.minimum(1.0, g.row_max(beta)).astype(np.float32)
            alive &= rng_mod.uniform(keys, "russian_roulette", depth, 1)[:, 0] < q
            beta = g.scale(beta, 1 / np.where(q > 0, q, 1))
        keep = np.flatnonzero(alive)
        d = np.take(wi, keep, axis=0)
        o = surf.spawn_rows(keep, d)
        # After a singular (perfectly smooth) lobe no light sample could have found the emitter
        # hit next: a pdf this large gives its emission an MIS weight of 1.
        prev_pdf = np.where(delta[keep], DELTA_PDF, pdf[keep].astype(np.float64))
        prev_p = np.take(surf.p, keep, axis=0)
        prev_n = np.take(recv_n, keep, axis=0)
        if record is not None and first:
            record.update(rows=pix[keep], origin=o, dir=d, pdf=prev_pdf, vertex=prev_p, normal=prev_n,
                          bsdf_weight=np.take(bsdf_weight, keep, axis=0))
        if len(keep) == 0:
            break
        tmax = np.full(len(keep), RAY_TMAX, np.float32)
        pix, beta, keys, passes, crossings = (pix[keep], np.take(beta, keep, axis=0), keys[keep], passes[keep],
                                              crossings[keep])
        after_diffuse = diffuse[keep]
        min_pdf = np.where(delta[keep], min_pdf[keep], np.minimum(min_pdf[keep], pdf[keep]))
        # prev_p is indexed by the next iteration's hit rows, which index the kept paths.
    return SampleResult(acc.L, alpha, depth_aov, normal_aov, acc.nonfinite)


# Rows (pixel samples) of one trace_paths call at most, when several samples of a small frame go in
# one call: a frame of few pixels pays each numpy call's fixed cost per sample (160 x 90: 14 400 rows
# a call), so its samples are traced together, up to the chunk size a thread works in.
def samples_per_call(n: int, samples: int, runner) -> int:
    """How many of a frame's samples one pass of trace_paths takes: as many as fill the runner's
    chunks (runner.chunk rows, one per thread), at least 1."""
    return max(1, min(samples, (runner.chunk * runner.threads) // max(n, 1)))


def render_samples(ctx, camera, film, seed: int, on_sample=None, should_cancel=None, timer=None):
    """The path tracer's samples of one frame, added to `film`: ``settings.samples`` paths per pixel,
    traced over pixel chunks on all threads (parallel.py), several samples per pass on small frames
    (samples_per_call; the same image: every number is keyed by pixel and sample, and the film adds
    the samples in order).  The first vertex's light
    choice is stratified over the pixel's samples (rng.stratum), and so are the pixel jitter (and
    lens position), its light sample's position and its BSDF direction (rng.stratified_2d).  should_cancel() is polled before
    every pass, on_sample(k, film) runs after each sample.  Returns (non-finite contributions zeroed,
    cancelled)."""
    s = ctx.settings
    n = s.width * s.height
    phase = rng_mod.pixel_phase(seed, n)
    nonfinite = 0
    per_call = samples_per_call(n, s.samples, ctx.runner)
    k = 0
    while k < s.samples:
        if should_cancel is not None and should_cancel():
            return nonfinite, True
        t0 = time.perf_counter()
        m = min(per_call, s.samples - k)
        if m == 1:
            keys, rays = sample_rays(camera, s, seed, k, count=s.samples)
            u0 = rng_mod.stratum(phase, k, s.samples)
            index, pix = k, None
        else:
            # Rows sample-major: row j * n + p is pixel p's sample k + j.
            index, pix = np.repeat(np.arange(k, k + m), n), np.tile(np.arange(n), m)
            keys, rays = sample_rays_at(camera, s, seed, index, (0, n), pix, s.samples, index, point_set=0)
            u0 = rng_mod.stratum(np.tile(phase, m), index, s.samples)
        # The first vertex's light sample and BSDF direction, stratified over the pixel's samples too.
        strata = {p: rng_mod.stratified_2d(seed, p, 0, index, s.samples, n, 0, pix) for p in ("light_sample", "bsdf")} \
            if s.samples > 1 else None
        if timer is not None:
            timer.add("camera_rays", time.perf_counter() - t0)
        t0 = time.perf_counter()

        def trace_rows(a, b):
            rec = {} if s.denoising_passes else None
            r = trace_paths(ctx, rays.rows(a, b), keys[a:b], light_u0=u0[a:b], record=rec,
                            first_u=None if strata is None else {p: v[a:b] for p, v in strata.items()})
            if m > 1:
                return r, rec
            film.add_rows(a, b, r.radiance, r.alpha, r.depth, r.normal)
            if rec is not None:
                add_denoising_features(ctx, film, a, b, rays.rows(a, b), keys[a:b], rec["hits"], camera)
            return r.nonfinite
        parts = ctx.runner.map(trace_rows, m * n)
        if m == 1:
            nonfinite += sum(parts)       # the chunks added their rows of the sample themselves
        else:
            # The film takes the samples one by one, in order, from this thread (chunks may hold
            # rows of the same pixel); on_sample sees it after each.
            r = SampleResult.concat([p for p, _ in parts])
            hits = concat([rec["hits"] for _, rec in parts]) if s.denoising_passes else None
            nonfinite += r.nonfinite
        for j in range(m):
            if m > 1:
                a, b = j * n, (j + 1) * n
                film.add_rows(0, n, r.radiance[a:b], r.alpha[a:b], r.depth[a:b], r.normal[a:b])
                if hits is not None:
                    add_denoising_features(ctx, film, 0, n, rays.rows(a, b), keys[a:b], rows_of(hits, a, b), camera)
            film.end_sample()
            if timer is not None:
                timer.add("path_tracing", time.perf_counter() - t0)
            if on_sample is not None:
                on_sample(k + j + 1, film)
            t0 = time.perf_counter()
        k += m
    return nonfinite, False


def add_denoising_features(ctx, film, a, b, rays, keys, first_hits, camera):
    """Denoising Normal and Denoising Albedo of pixels a..b-1 of one sample, into the film."""
    normal, albedo = denoising.features(ctx, rays, keys, first_hits, camera)
    film.add_sum_rows("Denoising Normal", a, b, normal)
    film.add_sum_rows("Denoising Albedo", a, b, albedo)


def suffix_vertices(max_bounces: int) -> int:
    """Vertices of a suffix path from x_s (depths 1 .. max_bounces + 1), as path records hold them."""
    return max_bounces + 1


def replay_suffix(ctx, xv: np.ndarray, xs, tri, b1, b2, keys, record: bool = True):
    """Trace again the suffix path that leaves x_s (triangle `tri` of ctx's geometry, barycentrics
    b1, b2) with its stored random key, in ctx's scene: ReSTIR GI's deterministic shift of a sample
    into another frame (the random numbers ReSTIR PT stores with its samples, rng.py).  xv: the
    receivers the rays arrive from, which set the direction into x_s.  Returns (L_o, the replayed
    paths' PathRecord or None when not record)."""
    d = xs - xv.astype(np.float64)
    dist = np.sqrt(g.dot(d, d))
    dirs = (d / np.where(dist > 0, dist, 1)[:, None]).astype(np.float32)
    n = len(xs)
    rays = Rays(xv.astype(np.float32), dirs, np.full(n, RAY_TMAX), np.ones(n, np.float32))
    first = Hits(tri.astype(np.int32), dist.astype(np.float32), b1.astype(np.float32), b2.astype(np.float32))
    path = PathRecord.empty(n, suffix_vertices(ctx.settings.max_bounces)) if record else None
    L = trace_paths(ctx, rays, keys, first_bounce=1, first_hits=first, skip_first_emission=True,
                    want_aovs=False, prev_pdf=np.zeros(n), prev_p=xv, path=path).radiance
    return L, path
