"""The Denoising Normal and Denoising Albedo passes, with Cycles' meaning, for Blender's Denoise node.

Cycles (``kernel/film/denoising_passes.h``) writes them at the first surface of the camera path
whose closures are not mostly specular: it sums each BSDF closure's normal by its sample weight
(all closures) and the albedo of the closures rougher than GGX alpha 0.075 (roughness 0.27); a
surface where specular-like closures hold 75 % or more of the sample weight is passed, its
specular albedo multiplying what is found beyond.  Emission and background seen on the way add
to the albedo.  The normal is in camera space (x right, y up, z forward), as OIDN receives it.

Our surfaces have at most two closures (bsdf.Lobes): the diffuse one (sample weight: its mean
albedo) and the GGX lobe (sample weight: its mean tint times its Fresnel reflectance towards the
viewer, the albedo Cycles estimates).  The features follow the camera path: through transparent
surfaces as the path passed them (the first hits trace_paths recorded) and, from a mostly specular
surface, along a direction sampled from its GGX lobe.
"""
from __future__ import annotations

import numpy as np

from . import bsdf
from . import geometry as g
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
    """(diffuse weight, specular weight, specular albedo (N, 3), specular is rough) per point."""
    wd = lob.diffuse.astype(np.float64).mean(axis=1)
    if lob.specular is None:
        z = np.zeros(len(wd))
        return wd, z, np.zeros((len(wd), 3)), np.zeros(len(wd), bool)
    cos = np.clip(wo_l[:, 2], 0, 1)
    m = 1 - cos
    fres = lob.specular + (1 - lob.specular) * ((m * m) * (m * m) * m)[:, None]
    albedo_s = (fres * lob.has_spec[:, None]).astype(np.float64)
    rough = lob.alpha.astype(np.float64) ** 2 > SPECULAR_ALPHA ** 2
    return wd, albedo_s.mean(axis=1), albedo_s, rough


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
        lob = shading.lobes(ctx, surf)
        ng, ns, t, b = shading_frame(surf, wo, True)
        if lob.specular is not None:
            lob = lob.with_detail(surf, t, b, ns)
        wo_l = g.to_local(wo, t, b, ns)
        wd, ws, albedo_s, rough = _closures(lob, wo_l)
        n_spec = ns if surf.ns_spec is None else np.where(surf.detail[:, None], surf.ns_spec, ns)
        total = wd + ws
        nonspec = wd + np.where(rough, ws, 0)
        done = (total == 0) | (nonspec * 4 > total) | (depth == MAX_SPECULAR_CHAIN)
        nsum = ns * wd[:, None] + n_spec * ws[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            navg = np.where((total > 0)[:, None], nsum / np.where(total > 0, total, 1)[:, None], 0)
        rows = np.flatnonzero(done)
        normal[pix[idx[rows]]] = navg[rows] @ basis.T
        diffuse_like = lob.diffuse[rows].astype(np.float64) + np.where(rough[rows, None], albedo_s[rows], 0)
        albedo[pix[idx[rows]]] += thr[idx[rows]] * diffuse_like
        go = np.flatnonzero(~done)
        if len(go) == 0:
            break
        # Mostly specular: on along the GGX lobe, its albedo carried.
        sub = lob.take(go)
        sub.p_spec = np.ones(len(go), np.float32)
        wi_l, _f, pdf = bsdf.sample(sub, np.take(wo_l, go, axis=0),
                                    rng_mod.uniform(keys[pix[idx[go]]], "misc", 100 + depth, 3), True)
        wi = g.to_world(wi_l, np.take(t, go, axis=0), np.take(b, go, axis=0), np.take(ns, go, axis=0)).astype(np.float32)
        ok = (pdf > 0) & (g.dot(wi, np.take(ng, go, axis=0)) > 0)
        go, wi = go[ok], wi[ok]
        thr_next = thr[idx[go]] * albedo_s[go]
        o = surf.take(go).spawn_rows(np.arange(len(go)), wi)
        pix, thr, d = pix[idx[go]], thr_next, wi
        hits = ctx.tracer.intersect(o, d, np.full(len(go), RAY_TMAX, np.float32))
    return normal, albedo
