"""ReSTIR GI (Ouyang et al. 2021) for one frame: initial candidates -> temporal reuse -> spatial reuse
-> final shading, for each of ``samples`` independent reservoir chains per pixel.

Split of the pixel estimate (so that "reuse off" is exactly the path tracer):
* direct: emission seen by the camera, NEE at x_v, and emission found by x_v's BSDF ray (with MIS);
* indirect: f(x_v) cos W L_o(x_s), the resampled reconnection to x_s, where L_o is the light
  *reflected* at x_s by the path tracer's suffix (NEE + MIS up to the bounce limit).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import direct_allocation
from . import geometry as g
from .boiling_filter import boiling
from .geometry import luminance
from . import microfacet as mf
from . import restir_di
from . import rng as rng_mod
from . import shading
from .camera import Rays, project, sample_rays, sample_rays_at
from .gbuffer import GBuffer
from .history import ChainState, History, frame_signature, instance_keys, instance_maps, lighting_signature
from .parallel import concat, rows_of
from .path_record import PathRecord, SceneChange
from .path_tracer import SampleResult, add_denoising_features, suffix_vertices, trace_paths
from .reservoir import Reservoirs
from .shift import (reconnection, rough_enough, specular_x_s, splits_specular_bounces, target, transmittance_to,
                    visible)
from .spatial_reuse import spatial_reuse
from .temporal_reuse import temporal_pass
from .tracer import Hits

GLOSSY_BLEND = (0.2, 0.4)  # x_v roughness range over which ReSTIR fades in over the pixel's own sample


@dataclass
class FrameStats:
    reused_temporal: int = 0
    replays: int = 0            # suffix paths replayed by the temporal pass (both frames' scenes)
    replays_skipped: int = 0    # replays shown unnecessary (path_record.SceneChange)
    reused_spatial: int = 0
    reused_temporal_direct: int = 0   # pixels whose ReSTIR DI sample came from the previous frame
    boiling_dropped: int = 0          # reservoirs (GI and DI) the boiling filter emptied
    extra_direct_paths: int = 0       # direct-light paths beyond restir_direct_samples (direct_allocation)
    fewer_direct_paths: int = 0       # and those quiet pixels left out (direct_allocation.FEWER)
    nonfinite: int = 0


def reuse_weight(lobes) -> np.ndarray:
    """How much of x_v's estimate comes from ReSTIR rather than its own path sample (RTXDI final MIS).

    1 for rough and diffuse surfaces; fades to 0 with the share of smooth specular lobes (mirrors
    stay path traced), and 0 where a lobe refracts or is singular (a reconnection cannot carry light
    from behind the surface or along a delta lobe, so glass and mirrors keep their own path sample).  A fixed function of the material, so the
    blend of two unbiased estimates is unbiased.
    """
    if lobes.mf is None:
        return np.ones(len(lobes.diffuse), np.float32)
    lo, hi = GLOSSY_BLEND
    keep = np.clip((hi - np.sqrt(lobes.mf.alpha.astype(np.float64))) / (hi - lo), 0, 1)   # 1 below lo
    total = lobes.sw_diffuse.astype(np.float64) + lobes.sw_mf.astype(np.float64).sum(axis=1)
    own = (lobes.sw_mf * keep * lobes.present()).sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        share = np.where(total > 0, own / np.where(total > 0, total, 1), 0)
    # A singular lobe's light is outside what reconnections estimate (their f cos has no delta).
    singular = np.any(lobes.present() & (lobes.mf.alpha.astype(np.float64) ** 2 <= mf.ROUGHNESS_SQ_THRESH), axis=1)
    return np.where(lobes.transmissive() | singular, 0, 1 - share).astype(np.float32)


def _camera_weighted(light, prefix, rows):
    """light (R, 3) of paths `rows` times each path's own camera-ray weight at its x_v (trace_paths'
    "prefix": the transparent surfaces it passed; None: 1)."""
    if prefix is None:
        return light
    w = np.take(prefix, rows, axis=0)
    return light * (w if w.ndim == 2 else w[:, None])


def continue_from_x_s(ctx, rays, rec: dict, keys, hit: np.ndarray, path=None, record=None):
    """The direct-light path of trace_paths' record rec continued from its BSDF ray's hits `hit`
    (x_s; emission there excluded, the direct light took it by MIS): (x_s hits, suffix
    SampleResult, the weight the path sample multiplies L_o by: the bounce's value / pdf as the
    path took it, times the transparent surfaces it passed on the way to x_s)."""
    nh, rows = rec["next_hits"], rec["rows"]
    sub = type(rays)(rec["origin"][hit], rec["dir"][hit], np.full(len(hit), np.float32(1e30)),
                     np.ones(len(hit), np.float32))
    sub.z_offset = 0.0
    first = Hits(nh.tri[hit], nh.t[hit], nh.u[hit], nh.v[hit])
    suffix = trace_paths(ctx, sub, keys[rows[hit]], first_bounce=1, first_hits=first, skip_first_emission=True,
                         want_aovs=False, prev_pdf=rec["pdf"][hit], prev_p=rec["vertex"][hit],
                         prev_n=rec["normal"][hit], path=path, record=record)
    weight = rec["bsdf_weight"][hit].astype(np.float64)
    if "next_choice" in rec:
        weight = weight * rec["next_weight"][hit]
    return first, suffix, weight


def specular_bounce_light(ctx, rays, rec: dict, keys, skip: np.ndarray):
    """(rows, (R, 3) light, non-finite contributions zeroed) of one direct-light path (trace_paths'
    record rec, with its BSDF ray):
    where that ray's first hit is a specular_x_s, the path continued from there, weighed as the
    chain's own path sample is (the bounce's value / pdf times the suffix's radiance, emission at
    x_s excluded: the direct light took it, by MIS).  Paths in skip (traced whole) are left out."""
    empty = np.zeros(0, np.int64), np.zeros((0, 3)), 0
    if "next_hits" not in rec or "rows" not in rec:
        return empty
    nh, rows = rec["next_hits"], rec["rows"]
    hit = np.flatnonzero(nh.hit)
    if len(skip):
        hit = hit[~np.isin(rows[hit], skip)]
    if len(hit) == 0:
        return empty
    hit = hit[specular_x_s(ctx, ctx.tracer.surface(nh, hit))]
    if len(hit) == 0:
        return empty
    _first, suffix, weight = continue_from_x_s(ctx, rays, rec, keys, hit)
    return rows[hit], weight * suffix.radiance, suffix.nonfinite


def initial_candidates(ctx, rays, keys, light_u0=None, direct_paths=(), want_aovs=True, out=None, first_u=None,
                       direct_reuse=None, want_variance=False):
    """Direct light at x_v and one BSDF-sampled reconnection candidate per pixel (paper Alg. 2).

    Direct light (which ReSTIR GI does not resample) is the mean of 1 + len(direct_paths) camera
    paths of length 0 -- the first with NEE and a BSDF ray with MIS (that ray is also the chain's
    candidate), the others NEE only (trace_paths nee_only) -- each through its own jittered pixel
    position: one camera position with several light samples left the edges of visible emitters aliased
    (most of the remaining direct-light error of the bundled animation).  Where such a path's
    first surface takes nothing from reuse (reuse_weight 0: glass, mirrors) it is traced whole
    instead (traced_whole): those pixels then have D path samples, not the chain's one, and
    final shading weighs the chain's own one by 1 / D.  Likewise, where a path's BSDF ray at x_v
    lands on a surface no reconnection can reach (specular_x_s: the caustics seen on a floor next to
    a glass ball), the light through it is the mean over the D paths continued from there, and the
    chain's candidate leaves it out (weight 0): the reservoirs estimate the light through rough x_s
    only, the D paths the rest (splits_specular_bounces; the extra paths then keep their BSDF ray).
    Unbiased because the split is a fixed function of the path's x_s.  The chain's G-buffer
    and candidate come from the first path.  light_u0 / direct_paths = [(rays, keys, light_u0,
    light sample position (R, 2) or None, the R pixels of the path or None: all)] carry stratified
    light choices (rng.stratum) and
    positions (rng.stratified_2d); first_u: the first path's (trace_paths).  direct_reuse: ReSTIR
    DI's eligibility (lobes, points) -> bool, where DI will replace the first path's direct light:
    those first vertices take no light sample (trace_paths skip_first_nee).

    Returns (direct SampleResult, G-buffer, initial reservoirs, own path-sample contribution,
    the Diffuse Direct pass of the direct paths, the first path's (radiance, Diffuse Direct, camera
    emission, BSDF ray (bsdf_ray_per_pixel), the pixels ReSTIR DI takes over (N,) bool), the light
    through specular x_s (the mean over the pixel's paths), and with want_variance the sample
    variance of one path's direct light per pixel (direct_allocation.path_variance), else None).
    out: empty Reservoirs to fill (rows of a frame-wide set, so chunks need no join); None: new ones.
    """
    n = len(rays.origin)
    D = 1 + len(direct_paths)
    split = splits_specular_bounces(ctx, D)
    traced = np.zeros((n, 3))     # light through a specular x_s, summed over the D paths
    rec = {}
    direct = trace_paths(ctx, rays, keys, max_bounces=0, record=rec, want_aovs=want_aovs, light_u0=light_u0,
                         first_u=first_u, skip_first_nee=direct_reuse)
    # The first path alone (ReSTIR DI replaces its share of the direct-light average): its radiance,
    # Diffuse Direct, and the emission its camera ray found.
    passes = ctx.settings.light_passes
    diff_direct = diffuse_direct(ctx, direct.radiance, rec["hits"]) if passes else np.zeros((n, 3))
    di_rows = np.zeros(n, bool)
    di_rows[rec.get("nee_skipped", np.zeros(0, np.int64))] = True
    first_path = (direct.radiance.copy(), diff_direct.copy(), rec.get("emitted", np.zeros((n, 3))).copy(),
                  bsdf_ray_per_pixel(rec, n), di_rows)
    count = np.ones(n, np.int32)      # direct-light paths of each pixel
    # Two variances per pixel (direct_allocation.counts): of everything the D paths estimate (each
    # path's direct light, its light through a specular x_s and, where it is traced whole, all of its
    # light; the first path's share past x_v is known at the end), and of their direct light alone.
    x1 = direct.radiance.sum(axis=1) if want_variance else None
    # Sums of the values and their squares, full then direct, from the first path's direct light.
    sums = [x1.copy(), x1 * x1, x1.copy(), x1 * x1] if want_variance else None
    if direct_paths:
        # The other direct-light paths in one trace (a trace's cost at these sizes is mostly per
        # call; every random number is keyed by ray).  Path j covers pixels rows_j (None: all).
        m = len(direct_paths)
        every = np.arange(n)
        pix = [every if p[4] is None else p[4] for p in direct_paths]
        bounds = np.cumsum([0] + [len(r) for r in pix])
        pix_x = np.concatenate(pix)
        for r in pix:
            count[r] += 1

        def cat(k):      # keys, light_u0 or light sample positions of every path, or None
            return None if direct_paths[0][k] is None else np.concatenate([p[k] for p in direct_paths])
        rays_x = Rays.gather([(p[0], np.arange(len(r))) for p, r in zip(direct_paths, pix)])
        keys_x, u0_x, u2_x = cat(1), cat(2), cat(3)
        total = direct.radiance.copy()
        rec_x = {}
        # NEE alone saves the BSDF ray, unless the ray may find a specular x_s (split).
        extra = trace_paths(ctx, rays_x, keys_x, max_bounces=0, want_aovs=False, light_u0=u0_x, record=rec_x,
                            nee_only=not split, first_u=None if u2_x is None else {"light_sample": u2_x})
        direct.nonfinite += extra.nonfinite
        if passes:
            dd = diffuse_direct(ctx, extra.radiance, rec_x["hits"])
            for j in range(m):
                diff_direct[pix[j]] += dd[bounds[j]:bounds[j + 1]]
        # Where a path's first surface takes nothing from reuse (glass, mirrors), it is traced
        # whole, so such pixels get their count of path samples of their indirect light instead of
        # the chain's one (final shading weighs that one by 1 / count).
        idx, lob = rec_x.get("first_lobes", (np.zeros(0, np.int64), None))   # none: no ray hit
        direct_x = extra.radiance.sum(axis=1) if want_variance else None
        whole = idx[traced_whole(ctx, reuse_weight(lob))] if len(idx) else idx
        spec_x = np.zeros(len(pix_x)) if want_variance else None    # each path's light through specular x_s
        if split:
            rows_s, light_s, bad = specular_bounce_light(ctx, rays_x, rec_x, keys_x, whole)
            light_s = _camera_weighted(light_s, rec_x.get("prefix"), rows_s)
            np.add.at(traced, pix_x[rows_s], light_s)
            if want_variance:
                spec_x[rows_s] += light_s.sum(axis=1)
            direct.nonfinite += bad
        if len(whole):
            full = trace_paths(ctx, Rays.gather([(rays_x, whole)]), keys_x[whole], want_aovs=False,
                               light_u0=None if u0_x is None else u0_x[whole],
                               first_u=None if u2_x is None else {"light_sample": u2_x[whole]})
            direct.nonfinite += full.nonfinite
            extra.radiance[whole] = full.radiance
        for j in range(m):
            part = extra.radiance[bounds[j]:bounds[j + 1]]
            total[pix[j]] += part
            if want_variance:
                xj = part.sum(axis=1) + spec_x[bounds[j]:bounds[j + 1]]
                dj = direct_x[bounds[j]:bounds[j + 1]]
                for k, v in enumerate((xj, xj * xj, dj, dj * dj)):
                    sums[k][pix[j]] += v
        direct.radiance = total / count[:, None]
        diff_direct /= count[:, None]

    def variance(more=None):
        """(N, 2): the variances of the full and the direct-only value of one path; more: the
        first path's light past x_v (None: none)."""
        if not want_variance:
            return None
        s0, s1 = sums[0], sums[1]
        if more is not None:      # the first path's value is x1 + more: (x1 + more)^2 = x1^2 + more (2 x1 + more)
            s0, s1 = s0 + more, s1 + more * (2 * x1 + more)
        return np.stack([direct_allocation.path_variance(s0, s1, count),
                         direct_allocation.path_variance(sums[2], sums[3], count)], axis=1)
    gbuf = GBuffer.from_hits(ctx, rays, rec["hits"], rec.get("frame"))
    gbuf.weight = rec.get("prefix")
    res = Reservoirs.empty(n, suffix_vertices(ctx.settings.max_bounces)) if out is None else out
    res.M[gbuf.valid] = 1.0          # every visible pixel made one candidate, even a zero one
    own = np.zeros((n, 3))
    rows = rec.get("rows", np.zeros(0, np.int64))
    if ctx.settings.max_bounces == 0 or len(rows) == 0 or "next_hits" not in rec:
        return direct, gbuf, res, own, diff_direct, first_path, traced / count[:, None], variance()
    nh = rec["next_hits"]
    hit = np.flatnonzero(nh.hit)
    rows_h = rows[hit]
    if len(hit) == 0:
        return direct, gbuf, res, own, diff_direct, first_path, traced / count[:, None], variance()
    # The suffixes are recorded straight into the reservoirs' path fields (row rows_h[i] for path i).
    path = PathRecord(res.path_pt, res.path_kind, res.path_tri, rows=rows_h)
    rec_s = {}
    # own_weight: the pixel's own path sample is the bounce's value / pdf as the path took it (a
    # refraction or a singular lobe too, which the reconnection's f cos cannot express), times L_o.
    first, suffix, own_weight = continue_from_x_s(ctx, rays, rec, keys, hit, path=path, record=rec_s)
    # x_s's surface as the suffix computed it (every first hit is a surface hit).
    if "frame" in rec_s and len(rec_s["frame"][0]) == len(hit):
        surf, lob_s = rec_s["frame"][1], rec_s["frame"][7]
    else:
        surf = ctx.tracer.surface(first)
        lob_s = shading.lobes(ctx, surf)
    Lo = suffix.radiance.astype(np.float32)    # as the reservoir stores it, so targets match later ones
    # Orient n_s towards x_v: L_o is the radiance leaving that side.
    side = np.where(g.dot(surf.ng, (rec["vertex"][hit] - surf.p).astype(np.float32)) >= 0, 1, -1).astype(np.int8)
    ns = g.scale(surf.ng, side)
    p, _, term = reconnection(gbuf.recv.take(rows_h, lean=not ctx.plan.glossy), surf.p,
                              Lo, ctx.plan.glossy, ctx.settings.restir_target == "radiance", ns, want_fcos=False)
    pdf = rec["pdf"][hit]
    if "next_choice" in rec:
        # Transparent surfaces between x_v and x_s: the candidate's pdf includes the choices that
        # passed them and stopped at x_s (own_weight has their weights, transparency.py).
        pdf = pdf * rec["next_choice"][hit]
    with np.errstate(divide="ignore", invalid="ignore"):
        W = np.where((p > 0) & (pdf > 0), 1.0 / np.where(pdf > 0, pdf, 1), 0.0)   # W = w/(M p_hat) = 1/pdf
    own[rows_h] = own_weight * Lo
    more = None
    if want_variance:
        # The first path's light past x_v where that path is traced whole (the chain's own sample).
        more = np.zeros(n)
        wh = rows_h[traced_whole(ctx, reuse_weight(gbuf.recv.lobes)[rows_h])]
        more[wh] = _camera_weighted(own[wh], rec.get("prefix"), wh).sum(axis=1)
    g.put_rows(res.xs, rows_h, surf.p)
    g.put_rows(res.ns, rows_h, ns)
    res.s_side[rows_h] = side
    g.put_rows(res.Lo, rows_h, Lo)
    res.s_inst[rows_h] = ctx.geom.instance[surf.tri]
    res.s_prim[rows_h] = ctx.geom.primitive[surf.tri]
    res.s_b1[rows_h], res.s_b2[rows_h] = surf.b1, surf.b2
    res.s_key[rows_h] = keys[rows_h]
    res.s_rough[rows_h] = rough_enough(lob_s)
    res.W[rows_h] = W
    res.wsum[rows_h] = np.where(W > 0, p * W, 0.0)
    res.p_hat[rows_h], res.jterm[rows_h] = p, term
    if split:
        # Light through a specular x_s is no reservoir's: the chain's own such path is one of the D
        # paths' samples of it (where x_v takes something from reuse; elsewhere the path is whole).
        # The split's predicate at the point the ray hit, built as for the other paths (tracer.surface).
        spec = specular_x_s(ctx, ctx.tracer.surface(first)) & (reuse_weight(gbuf.recv.lobes)[rows_h] > 0)
        sr = rows_h[spec]
        light_sr = _camera_weighted(own[sr], rec.get("prefix"), sr)
        traced[sr] += light_sr
        if want_variance:
            more[sr] += light_sr.sum(axis=1)
        own[sr] = 0.0
        res.W[sr], res.wsum[sr], res.p_hat[sr] = 0.0, 0.0, 0.0
    return direct, gbuf, res, own, diff_direct, first_path, traced / count[:, None], variance(more)


def traced_whole(ctx, wr: np.ndarray) -> np.ndarray:
    """Where a direct-light path is traced whole (initial_candidates): its first surface takes
    nothing from reuse (reuse_weight wr = 0); nowhere without bounces."""
    return (wr == 0) & (ctx.settings.max_bounces > 0)


def bsdf_ray_per_pixel(rec: dict, n: int) -> tuple:
    """The first direct-light path's BSDF ray at x_v and what it hit, as per-pixel arrays (ReSTIR
    DI's BSDF candidate): (has a ray, origin, direction, pdf, hit triangle (-1: miss), t, u, v)."""
    has = np.zeros(n, bool)
    o, d = np.zeros((n, 3), np.float32), np.zeros((n, 3), np.float32)
    pdf = np.zeros(n)
    tri, t = np.full(n, -1, np.int32), np.zeros(n, np.float32)
    u, v = np.zeros(n, np.float32), np.zeros(n, np.float32)
    rows = rec.get("rows")
    if rows is not None and len(rows) and "next_hits" in rec:
        h = rec["next_hits"]
        has[rows] = True
        o[rows], d[rows], pdf[rows] = rec["origin"], rec["dir"], rec["pdf"]
        tri[rows], t[rows], u[rows], v[rows] = h.tri, h.t, h.u, h.v
    return has, o, d, pdf, tri, t, u, v


def diffuse_direct(ctx, radiance, hits) -> np.ndarray:
    """Cycles' Diffuse Direct of one camera path: its direct light without the emission it sees,
    divided by the diffuse colour of the surface that path hit."""
    _col, emitted, inv = shading.colour(ctx, hits.tri, hits.u, hits.v)
    return np.maximum(radiance - emitted, 0) * inv


def shade(ctx, gbuf: GBuffer, res: Reservoirs) -> np.ndarray:
    """f(x_v) cos W L_o with a final visibility ray (paper Eq. 8).

    Unbiased mode casts no final ray: there every sample a reservoir can hold reached x_v by a ray
    (the initial candidate) or passed the visibility test from x_v when it was shifted there
    (temporal and spatial reuse), and W > 0 only where that target, visibility included, was > 0."""
    n = len(res)
    out = np.zeros((n, 3))
    rows = np.flatnonzero(res.has_sample & gbuf.valid)
    if len(rows) == 0:
        return out
    recv = gbuf.recv.take(rows, lean=not ctx.plan.glossy)
    xs, ns, Lo = (np.take(a, rows, axis=0) for a in (res.xs, res.ns, res.Lo))
    _p, fcos = target(recv, xs, Lo, ctx.plan.glossy, ns=ns)
    vis = 1.0 if ctx.settings.restir_unbiased else visible(ctx.visibility, recv, xs, ns)
    contrib = fcos * Lo * (res.W[rows] * vis)[:, None]
    if ctx.plan.alpha:    # light from x_s through the transparent surfaces on the way (the target saw T > 0)
        contrib *= transmittance_to(ctx, recv, xs, ns)
    g.put_rows(out, rows, contrib)
    return out


def drop_boiling(res: Reservoirs, settings, stats=None):
    """RTXDI's boiling filter on GI reservoirs after temporal reuse (boiling_filter.py): the weight is
    lum(L_o) W; a dropped reservoir is emptied, M = 0 included (RTXDI_EmptyGIReservoir)."""
    weight = luminance(res.Lo.astype(np.float64)) * res.W
    drop = np.flatnonzero(boiling(np.where(res.has_sample, weight, 0.0), settings.width, settings.height,
                                  settings.restir_boiling_filter))
    res.W[drop], res.wsum[drop], res.p_hat[drop], res.M[drop] = 0.0, 0.0, 0.0, 0.0
    if stats is not None:
        stats.boiling_dropped += len(drop)


def di_bsdf_candidates(ctx) -> bool:
    """Whether ReSTIR DI takes the BSDF ray's emitter as a candidate: everywhere except behind
    transparent surfaces (its weight there holds the choices that passed them).  Without it, DI
    keeps to rough surfaces away from emitters (restir_di.eligible)."""
    return not ctx.plan.alpha


def direct_light_reuse(ctx, gbuf, keys, chain, phase, first, direct, direct_pass, temporal=None, stats=None):
    """ReSTIR DI for one chain (restir_di.py): where the first direct-light path's visible point is
    one DI can estimate, that path's share of the pixel's direct-light average becomes its camera
    ray's own emission plus the resampled light sample (the other paths keep theirs: each path is an
    unbiased estimate of the pixel, whatever the others hit).  direct (SampleResult) and direct_pass
    (Diffuse Direct) are updated in place.  temporal: (history, its chain, instance maps) when the
    previous frame's light samples may be reused.  Returns the reservoirs after temporal reuse (the
    history of the next frame)."""
    s = ctx.settings
    n = len(keys)
    D = s.restir_di_candidates
    # The pixels whose first path took no light sample at x_v (restir_di.eligible there).
    active = first[4]
    res = restir_di.LightReservoirs.empty(n)

    with_bsdf = di_bsdf_candidates(ctx)
    ray = first[3]

    def initial(a, b):
        gb = rows_of(gbuf, a, b)
        # Candidate j of chain c takes stratum j * chains + c: each chain's candidates spread over the
        # whole light choice (RIS needs each candidate's marginal only), the chains interleave.
        u0 = [rng_mod.stratum(phase[a:b], j * s.samples + chain, s.samples * D) for j in range(D)]
        bsdf_ray = None
        if with_bsdf:
            has, o, d, pdf, tri, t, u, v = (x[a:b] for x in ray)
            rr = np.flatnonzero(has)
            bsdf_ray = {"rows": rr, "origin": o[rr], "dir": d[rr], "pdf": pdf[rr],
                        "hits": Hits(tri[rr], t[rr], u[rr], v[rr])}
        res.put(np.arange(a, b), restir_di.initial_reservoirs(ctx, gb.recv, keys[a:b], D, chain, u0, bsdf_ray))
    ctx.runner.map(initial, n)
    if temporal is not None:
        hist, prev, maps, relight = temporal

        def temporal_chunk(a, b):
            # Over chunks of this frame's pixels (the previous frame's buffers stay whole).  A pixel's
            # temporal pass reads only its own fresh reservoir, so each chunk writes its rows back.
            out, took = restir_di.temporal_reuse(ctx, rows_of(gbuf, a, b), rows_of(res, a, b), active[a:b],
                                                 hist, prev, maps, keys[a:b], relight)
            res.put(slice(a, b), out)
            return took
        took = sum(ctx.runner.map(temporal_chunk, n))
        if stats is not None:
            stats.reused_temporal_direct += took
    if s.restir_boiling_filter > 0:
        weight = np.where(res.kind != restir_di.NONE, res.p_hat * res.W, 0.0)
        drop = np.flatnonzero(boiling(weight, s.width, s.height, s.restir_boiling_filter))
        res.W[drop], res.p_hat[drop], res.M[drop] = 0.0, 0.0, 0.0
        res.kind[drop] = restir_di.NONE
        if stats is not None:
            stats.boiling_dropped += len(drop)
    history = res
    radius = max(3.0, s.restir_radius * max(s.width, s.height))
    for k in range(s.restir_di_spatial_passes):
        res = restir_di.spatial_reuse(ctx, gbuf, res, active, keys, radius, k)
    light = np.zeros((n, 3))

    def final(a, b):
        light[a:b] = restir_di.shade(ctx, rows_of(gbuf, a, b), res.take(np.arange(a, b)), active[a:b],
                                     tested=s.restir_unbiased)
    ctx.runner.map(final, n)
    if s.clamp_direct > 0:
        limit = 3 * s.clamp_direct         # Cycles: the limit of the sum over RGB
        total = np.abs(light).sum(axis=1)
        light *= np.where(total > limit, limit / np.where(total > 0, total, 1), 1.0)[:, None]
    if gbuf.weight is not None:       # the camera ray's weight at x_v (transparent surfaces before it)
        light *= gbuf.weight
    rows = np.flatnonzero(active)
    radiance, diff, emitted = (a[rows] for a in first[:3])
    paths = s.restir_direct_samples
    direct.radiance[rows] += (emitted + light[rows] - radiance) / paths
    if s.light_passes:
        _col, _em, inv = shading.colour(ctx, gbuf.tri[rows], gbuf.b1[rows], gbuf.b2[rows])
        direct_pass[rows] += (light[rows] * inv - diff) / paths
    return history


def render_chains(ctx, scene, film, seed, history, on_sample=None, should_cancel=None, timer=None):
    """All reservoir chains of one frame, added to `film`; returns (history for the next frame,
    FrameStats, cancelled).  history: the previous frame's, already found usable for this frame
    (History.usable_for), or None."""
    settings = ctx.settings
    n = settings.width * settings.height
    stats = FrameStats()
    inst_keys = instance_keys(scene.instances)
    cam_name = getattr(scene.camera, "name", "")
    use_hist = history is not None
    sig = frame_signature(ctx, scene)
    lighting = lighting_signature(ctx, scene)
    light_layout = lighting_signature(ctx, scene, strengths=False)
    # ReSTIR DI reuses light samples while the lights stay the same, or change in strength or
    # colour only (restir_di.Relight re-weights them then).
    relight = None
    if (history is not None and history.lighting != lighting and history.light_layout is not None
            and history.light_layout == light_layout):
        relight = restir_di.Relight(ctx.lights, history.light_sources, history.light_radiance)
    refresh = False
    if use_hist:
        maps = instance_maps(history.inst_keys, inst_keys, history.geom, ctx.geom)
        # Any change a suffix can see makes the stored L_o stale: geometry, lights (all their
        # parameters), world, material values, the effects plan (lighting_signature).
        stale = history.stale or sig != history.scene_signature or lighting != history.lighting
        pol = settings.restir_refresh
        refresh = stale and (pol == "every_frame" or (pol == "every_n" and scene.frame % settings.restir_refresh_period == 0))
    else:
        stale = False
    change = None
    # Skipping needs stored L_o that belong to the previous frame's scene (not stale from an older one).
    if refresh and settings.restir_skip_unchanged_replays and not history.stale:
        emissive = ctx.mt.can_emit
        change = SceneChange.between(history.geom, ctx.geom, history.inst_keys, inst_keys, history.lighting, lighting,
                                     emissive)
    chains = []
    cancelled = False
    phase = rng_mod.pixel_phase(seed, n)
    m_pass = np.zeros(n)
    reused = np.zeros(n)
    diff_direct = np.zeros((n, 3))
    diff_indirect = np.zeros((n, 3))
    diff_color = np.zeros((n, 3))

    def tick(name, t0):
        if timer is not None:
            timer.add(name, time.perf_counter() - t0)

    use_di = settings.restir_di and ctx.plan.direct_reuse and ctx.plan.next_event and not ctx.lights.empty
    if use_di:
        with_bsdf = di_bsdf_candidates(ctx)

        def di_eligible(lob, points):
            return restir_di.eligible(ctx, lob, points, with_bsdf)
    else:
        di_eligible = None

    for c in range(settings.samples):
        if should_cancel is not None and should_cancel():
            cancelled = True
            break
        t0 = time.perf_counter()
        keys = rng_mod.path_keys(seed, c, n)
        # Direct light: D camera paths per chain, light choice stratified over all N x D of the pixel.
        D = settings.restir_direct_samples

        res = Reservoirs.empty(n, suffix_vertices(settings.max_bounces))     # filled chunk by chunk
        # Direct-light paths per pixel: D, and more where the last frame's varied (direct_allocation).
        # Not with ReSTIR DI: the first path's light is DI's there, and one path gives no variance.
        adaptive = settings.restir_adaptive_direct and D >= 2 and not use_di
        prev_var = (history.chains[c].direct_variance if adaptive and use_hist and c < len(history.chains)
                    else None)
        if prev_var is not None and len(prev_var) == n and len(history.chains[c].gbuf.valid) == n:
            # Moved to this frame's pixels: the last frame's visible points through this camera.
            hist_g = history.chains[c].gbuf
            seen = np.flatnonzero(hist_g.valid)
            col, row, depth = project(scene.camera, settings.width, settings.height, hist_g.recv.xv[seen],
                                      settings.pixel_aspect)
            prev_var = direct_allocation.reprojected(prev_var, seen, col, row, depth, settings.width, settings.height)
        else:
            prev_var = None
        per_pixel = direct_allocation.counts(prev_var, settings.width, settings.height, D)

        def extra_phase(a, rows, size):
            # The light-choice offset of an extra set's strata, independent of the first D's.
            return rng_mod.uniform(rng_mod.path_keys_at(seed, rng_mod.PIXEL_STREAM, a + rows), "light_strata", size,
                                   1)[:, 0]

        def initial(a, b):
            # Every stage runs over pixel chunks on all threads (parallel.py); chunk results are joined.
            u0 = [rng_mod.stratum(phase[a:b], c * D + j, settings.samples * D) for j in range(D)]
            # The N x D camera paths of a pixel also stratify their jitter and light sample position
            # (rng.stratified_2d), and the chains their first BSDF direction, as the path tracer's samples.
            count = settings.samples * D
            _k, rays = sample_rays(scene.camera, settings, seed, c, (a, b), count=count, stratum=c * D)
            light2 = [rng_mod.stratified_2d(seed, "light_sample", 0, c * D + j, count, b, a) if count > 1 else None
                      for j in range(D)]
            first_u = None if count <= 1 else {"light_sample": light2[0]}
            if first_u is not None and settings.samples > 1:
                first_u["bsdf"] = rng_mod.stratified_2d(seed, "bsdf", 0, c, settings.samples, b, a)
            # Quiet pixels trace only the first D / 2 paths of the set (direct_allocation.FEWER): a
            # partial set, each of whose paths stays uniform over the pixel and the light choice.
            extra = []
            for j in range(1, D):
                rows_j = np.flatnonzero(per_pixel[a:b] > j)
                keys_j, rays_j = sample_rays_at(scene.camera, settings, seed, rng_mod.DIRECT_STREAM + c * D + j,
                                                (a, b), rows_j, count, c * D + j, point_set=0)
                if len(rows_j) == b - a:
                    rows_j = None        # every pixel: initial_candidates' cheaper whole-chunk path
                pick = (lambda x: x) if rows_j is None else (lambda x: None if x is None else x[rows_j])
                extra.append((rays_j, keys_j, pick(u0[j]), pick(light2[j]), rows_j))
            # The extra paths of the pixels that take more (2 D to 16 D in all): their own stratified
            # set of D, 3 D, 7 D or 15 D paths (direct_allocation.LEVELS), keyed by the set's size.  A set of
            # its own, rather than more of the first D's, so that each pixel's paths are two whole
            # stratified sets (a partial set would add noise where the first D are well stratified).
            # The set's `size` paths are drawn in one call (the costs of a call dominate for the few
            # busiest pixels) and passed on path by path: the same numbers as one call per path.
            more = per_pixel[a:b] - D
            for size in np.unique(more[more > 0]).tolist():
                rows = np.flatnonzero(more == size)
                k_x = settings.samples * size
                r = len(rows)
                i = np.repeat(np.arange(size), r)          # path i of the set, row by row
                rows_all, index = np.tile(rows, size), c * size + i
                stream = rng_mod.ADAPTIVE_STREAM + (size * settings.samples + c) * size + i
                keys_x, rays_x = sample_rays_at(scene.camera, settings, seed, stream, (a, b), rows_all, k_x,
                                                index, point_set=size)
                u0_x = rng_mod.stratum(np.tile(extra_phase(a, rows, size), size), index, k_x)
                u2_x = rng_mod.stratified_2d(seed, "light_sample", size, index, k_x, b, a, rows_all)
                for j in range(size):
                    at = slice(j * r, (j + 1) * r)
                    extra.append((rays_x.rows(at.start, at.stop), keys_x[at], u0_x[at], u2_x[at], rows))
            out = initial_candidates(ctx, rays, keys[a:b], u0[0], extra, out=rows_of(res, a, b), first_u=first_u,
                                     direct_reuse=di_eligible, want_variance=adaptive)
            if settings.denoising_passes:
                gb = out[1]
                first = Hits(gb.tri.astype(np.int32), np.zeros(b - a, np.float32), gb.b1, gb.b2)
                add_denoising_features(ctx, film, a, b, rays, keys[a:b], first, scene.camera)
            return out
        parts = ctx.runner.map(initial, n)
        direct = SampleResult.concat([p[0] for p in parts])
        gbuf = concat([p[1] for p in parts], ctx.runner)
        own = np.concatenate([p[3] for p in parts])
        direct_pass = np.concatenate([p[4] for p in parts])
        specular_bounces = np.concatenate([p[6] for p in parts])
        stats.extra_direct_paths += int(np.maximum(per_pixel - D, 0).sum())
        stats.fewer_direct_paths += int(np.maximum(D - per_pixel, 0).sum())
        direct_variance = (direct_allocation.carried(prev_var, np.concatenate([p[7] for p in parts]))
                           if adaptive else None)
        initial_keys = res.s_key.copy()
        tick("restir_initial", t0)
        di_history = None
        if use_di:
            t0 = time.perf_counter()
            first = tuple(np.concatenate([p[5][i] for p in parts]) for i in range(3)) + (
                tuple(np.concatenate([p[5][3][i] for p in parts]) for i in range(8)),
                np.concatenate([p[5][4] for p in parts]))
            # Light samples are reused over frames while the lights stay the same.
            reuse = (use_hist and c < len(history.chains) and ctx.plan.temporal_reuse
                     and (lighting == history.lighting or relight is not None)
                     and history.chains[c].direct is not None)
            di_history = direct_light_reuse(ctx, gbuf, keys, c, phase, first, direct, direct_pass,
                                            (history, history.chains[c], maps, relight) if reuse else None, stats)
            tick("restir_di", t0)
        stats.nonfinite += direct.nonfinite
        t0 = time.perf_counter()
        if use_hist and c < len(history.chains) and ctx.plan.temporal_reuse and settings.max_bounces > 0:
            prev = history.chains[c]

            def temporal(a, b, canon=res):
                st = FrameStats()
                u = rng_mod.uniform(keys[a:b], "restir_select", 0, 1)[:, 0].astype(np.float64)
                out = temporal_pass(ctx, rows_of(gbuf, a, b), rows_of(canon, a, b), history, prev, maps, u,
                                    refresh, st, a, change)
                return out, st
            parts = ctx.runner.map(temporal, n)    # updates res in place, chunk by chunk
            for _, st in parts:
                stats.reused_temporal += st.reused_temporal
                stats.replays += st.replays
                stats.replays_skipped += st.replays_skipped
        if settings.restir_boiling_filter > 0:
            drop_boiling(res, settings, stats)
        tick("temporal_reuse", t0)
        temporal = res
        radius = (history.chains[c].radius.copy() if use_hist and c < len(history.chains)
                  else np.full(n, max(3.0, settings.restir_radius * max(settings.width, settings.height))))
        t0 = time.perf_counter()
        shaded = None    # the last spatial pass's light over all its candidates (spatial_reuse.py)
        if ctx.plan.spatial_reuse:
            passes = settings.restir_spatial_passes
            for k in range(passes):
                if k == passes - 1:
                    res, shaded = spatial_reuse(ctx, gbuf, res, radius, keys, k, stats, shade_all=True)
                else:
                    res = spatial_reuse(ctx, gbuf, res, radius, keys, k, stats)
        tick("spatial_reuse", t0)
        t0 = time.perf_counter()

        def final(a, b, res=res):
            """Final shading of pixels a..b-1, added to the film and the passes (each chunk writes
            only its own rows); returns the number of non-finite pixels zeroed."""
            gb = rows_of(gbuf, a, b)
            indirect = shade(ctx, gb, rows_of(res, a, b)) if shaded is None else shaded[a:b]
            wr = reuse_weight(gb.recv.lobes) * gb.valid
            # Where every direct-light path was traced whole, the chain's own path is one of D samples.
            own_share = np.where(traced_whole(ctx, wr), 1.0 / per_pixel[a:b], 1.0)
            mixed = wr[:, None] * indirect + ((1 - wr) * own_share)[:, None] * own[a:b]
            if gb.weight is not None:    # the camera ray's weight at x_v (transparent surfaces before it)
                mixed = mixed * gb.weight
            # The light through specular x_s carries each path's own camera weight already.
            mixed = mixed + specular_bounces[a:b]
            if settings.clamp_indirect > 0:
                # Clamp Indirect on the pixel's whole indirect estimate (Cycles clamps each path's,
                # camera weight included).
                limit = 3 * settings.clamp_indirect      # Cycles: the limit of the sum over RGB
                total = np.abs(mixed).sum(axis=1)
                mixed = mixed * np.where(total > limit, limit / np.where(total > 0, total, 1), 1.0)[:, None]
            radiance = direct.radiance[a:b] + mixed
            bad = ~np.isfinite(radiance[:, 0] + radiance[:, 1] + radiance[:, 2])
            radiance[bad] = 0
            film.add_rows(a, b, radiance, direct.alpha[a:b], direct.depth[a:b], direct.normal[a:b])
            m_pass[a:b] += res.M[a:b]
            reused[a:b] += res.has_sample[a:b] & (res.s_key[a:b] != initial_keys[a:b])
            if settings.light_passes:
                # Cycles-style light passes: light divided by the diffuse colour (Combined = (Dir + Ind) *
                # Col + emission).  Direct: per direct-light path, with that path's own surface
                # (diffuse_direct); indirect belongs to the chain's G-buffer surface.
                col, _emitted, inv = shading.colour(ctx, gb.tri, gb.b1, gb.b2)
                diff_direct[a:b] += direct_pass[a:b]
                diff_indirect[a:b] += mixed * inv
                diff_color[a:b] += col
            return int(bad.sum())
        stats.nonfinite += sum(ctx.runner.map(final, n))
        film.end_sample()
        tick("shade", t0)
        # History for the next frame: the temporal reservoirs (the paper's layout).  Carrying the final,
        # spatially reused ones (as RTXDI does) would let samples migrate between pixels, which breaks
        # the per-pixel age bound.
        chains.append(ChainState(gbuf, temporal, radius, di_history, direct_variance))
        if on_sample is not None:
            on_sample(c + 1, film)
    k = max(len(chains), 1)
    film.extra.update({"ReSTIR M": m_pass / k, "ReSTIR Reused": reused / k})
    if settings.light_passes:
        film.extra.update({"Diffuse Direct": diff_direct / k, "Diffuse Indirect": diff_indirect / k,
                           "Diffuse Color": diff_color / k})
    new_hist = History(settings.history_key(), scene.frame, scene.camera, cam_name, ctx.geom, ctx.tracer,
                       inst_keys, chains, sig, stale and not refresh, ctx, lighting, scene.origin,
                       light_layout, *restir_di.light_entries(ctx.lights)) if chains and not cancelled else None
    return new_hist, stats, cancelled
