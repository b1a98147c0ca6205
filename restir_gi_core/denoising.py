"""The Denoising Normal and Denoising Albedo passes, with Cycles' meaning, for Blender's Denoise node.

Cycles (``kernel/film/denoising_passes.h``) writes them at the first surface of the camera path
whose closures are not mostly specular: it sums each BSDF closure's normal by its sample weight
(all closures) and the albedo of the closures rougher than GGX alpha 0.075 (roughness 0.27); a
surface where specular-like closures hold 75 % or more of the sample weight is passed, its
specular albedo multiplying what is found beyond.  Emission and background seen on the way add
to the albedo.  The normal is in camera space (x right, y up, z forward), as OIDN receives it.

Our closures are bsdf.Lobes: the diffuse one (sample weight: its mean weight) and the microfacet
lobes with Cycles' sample weights and albedo estimates (microfacet.estimate_albedo).  The features
follow the camera path: through transparent surfaces as the path passed them (the first hits
trace_paths recorded) and, from a mostly specular surface, along a direction sampled from its
specular lobes (reflected or refracted).
"""
from __future__ import annotations

import numpy as np

from . import bsdf
from . import geometry as g
from . import microfacet as mf
from . import rng as rng_mod
from . import shading
from .shading import shading_frame
from .tracer import RAY_TMAX, Hits

SPECULAR_ALPHA = 0.075          # Cycles: closures with alpha_x alpha_y <= 0.075^2 count as specular
MAX_SPECULAR_CHAIN = 8          # surfaces followed before the features are taken where the path is


def camera_basis(camera) -> np.ndarray:
    """Rows: the camera's right, up and forward axes in world space (Cycles' camera space)."""
    rot = np.asarray(camera.matrix, np.float64)[:3, :3]
    scale = np.linalg.norm(rot, axis=0)
    rot = rot / np.where(scale > 0, scale, 1)
    return np.stack([rot[:, 0], rot[:, 1], -rot[:, 2]])


def _closures(lob, wo_l):
    """Per point: (sample weight of all closures, of the non-specular ones, albedo of the
    non-specular closures (N, 3), of the specular ones (N, 3), the specular lobes as a mask (N, K)
    or None)."""
    wd = lob.diffuse.astype(np.float64).mean(axis=1) if lob.sw_diffuse is None else lob.sw_diffuse.astype(np.float64)
    n = len(wd)
    diffuse_like = lob.diffuse.astype(np.float64)
    if lob.mf is None:
        return wd, wd, diffuse_like, np.zeros((n, 3)), None
    cos_v = np.clip(bsdf.lobe_view_cosine(lob, wo_l), 0, 1)
    present = lob.present()
    specular = present & (lob.mf.alpha <= SPECULAR_ALPHA)
    sw = lob.sw_mf.astype(np.float64) * present
    total = wd + sw.sum(axis=1)
    nonspec = wd + (sw * ~specular).sum(axis=1)
    albedo_s = np.zeros((n, 3))
    for k in range(lob.slots):
        if not present[:, k].any():
            continue
        a = lob.mf_weight[:, k].astype(np.float64) * mf.estimate_albedo(lob.slot(k), cos_v) * present[:, k, None]
        diffuse_like += np.where(specular[:, k, None], 0, a)
        albedo_s += np.where(specular[:, k, None], a, 0)
    return total, nonspec, diffuse_like, albedo_s, specular


def features(ctx, rays, keys: np.ndarray, first_hits: Hits, camera):
    """(normal (N, 3) in camera space, albedo (N, 3)) float64 of one sample's camera rays, given their
    first hits (after the transparent surfaces they passed)."""
    n = len(rays.origin)
    normal = np.zeros((n, 3))
    albedo = np.zeros((n, 3))
    basis = camera_basis(camera)
    thr = np.ones((n, 3))
    pix = np.arange(n)
    d = rays.dir
    hits = first_hits
    world = ctx.lights.world if (ctx.plan.world_lighting and not ctx.settings.film_transparent) else None
    for depth in range(MAX_SPECULAR_CHAIN + 1):
        miss = np.flatnonzero(~hits.hit)
        if len(miss) and world is not None:
            albedo[pix[miss]] += thr[miss] * world[None, :]
        idx = np.flatnonzero(hits.hit)
        if len(idx) == 0:
            break
        wo = -np.take(d, idx, axis=0)
        surf = shading.surface(ctx, hits, idx, wo)
        albedo[pix[idx]] += thr[idx] * shading.emission(ctx, surf.tri, surf.b1, surf.b2)
        lob = shading.lobes(ctx, surf, wo)
        ng, ns, t, b = shading_frame(surf, wo, True)
        lob = lob.with_detail(surf, t, b, ns)
        wo_l = g.to_local(wo, t, b, ns)
        total, nonspec, diffuse_like, albedo_s, specular = _closures(lob, wo_l)
        n_spec = ns if surf.ns_spec is None else np.where(surf.detail[:, None], surf.ns_spec, ns)
        done = (total == 0) | (nonspec * 4 > total) | (depth == MAX_SPECULAR_CHAIN)
        wd = lob.diffuse.astype(np.float64).mean(axis=1) if lob.sw_diffuse is None else lob.sw_diffuse.astype(np.float64)
        nsum = ns * wd[:, None] + n_spec * (total - wd)[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            navg = np.where((total > 0)[:, None], nsum / np.where(total > 0, total, 1)[:, None], 0)
        rows = np.flatnonzero(done)
        normal[pix[idx[rows]]] = navg[rows] @ basis.T
        albedo[pix[idx[rows]]] += thr[idx[rows]] * diffuse_like[rows]
        go = np.flatnonzero(~done)
        if len(go) == 0:
            break
        # Mostly specular: on along a specular lobe (reflected or refracted), its albedo carried.
        sub = lob.take(go)
        sub.sw_diffuse = np.zeros(len(go), np.float32)
        sub.sw_mf = np.where(specular[go], sub.sw_mf, 0).astype(np.float32)
        wi_l, _f, pdf, _delta, transmit, _diffuse = bsdf.sample(sub, np.take(wo_l, go, axis=0),
                                                      rng_mod.uniform(keys[pix[idx[go]]], "misc", 100 + depth, 3))
        wi = g.to_world(wi_l, np.take(t, go, axis=0), np.take(b, go, axis=0), np.take(ns, go, axis=0)).astype(np.float32)
        ok = (pdf > 0) & ((g.dot(wi, np.take(ng, go, axis=0)) > 0) != transmit)
        go, wi = go[ok], wi[ok]
        thr_next = thr[idx[go]] * albedo_s[go]
        o = surf.take(go).spawn_rows(np.arange(len(go)), wi)
        pix, thr, d = pix[idx[go]], thr_next, wi
        hits = ctx.tracer.intersect(o, d, np.full(len(go), RAY_TMAX, np.float32))
    return normal, albedo
