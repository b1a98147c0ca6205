"""The study's references: our path tracer at high spp (cached on disk with its per-pixel variance,
so asking for more samples renders only the extra ones) and Cycles (the check of ours)."""
from __future__ import annotations

import json
import os
import time

import numpy as np
from restir_gi_core import RenderSettings, render_frame
from restir_gi_core.geometry import luminance

from ..harness import configure_cycles, open_scene, render_still
from ..images import read_exr, write_exr

SEED = 424242


def reference(cache_dir, name, scene, w, h, bounces, min_spp):
    """Our path-traced reference of `scene` with at least min_spp samples: (image, spp, relative RMS
    standard error of its luminance)."""
    os.makedirs(cache_dir, exist_ok=True)
    tag = f"{name}_{w}x{h}_b{bounces}_f{scene.frame}"
    meta_p = os.path.join(cache_dir, tag + ".json")
    spp, mean, m2 = 0, None, None          # running mean image and sum of squared luminance deviations
    if os.path.exists(meta_p):
        with open(meta_p) as f:
            meta = json.load(f)
        spp = meta["spp"]
        mean = read_exr(os.path.join(cache_dir, tag + ".exr"))["RGB"].astype(np.float64)
        var_of_mean = read_exr(os.path.join(cache_dir, tag + "_variance.exr"))["Y"][..., 0].astype(np.float64)
        m2 = var_of_mean * spp * (spp - 1)
        if spp >= min_spp:
            return mean, spp, meta["std_error"]
    extra = min_spp - spp
    r = render_frame(scene, RenderSettings(w, h, samples=extra, max_bounces=bounces, seed=SEED + spp))
    img = r.passes["Combined"][..., :3].astype(np.float64)
    var_b = r.film.luminance_variance().astype(np.float64) * extra * (extra - 1)   # sum of squares of the batch
    if mean is None:
        mean, m2 = img, var_b
    else:   # Chan et al.'s parallel merge of two (mean, M2) batches, on luminance for the variance
        delta = luminance(img) - luminance(mean)
        m2 = m2 + var_b + delta ** 2 * spp * extra / (spp + extra)
        mean = (mean * spp + img * extra) / (spp + extra)
    spp += extra
    var_of_mean = m2 / (spp * (spp - 1))
    std_error = float(np.sqrt(np.mean(var_of_mean)) / np.sqrt(np.mean(luminance(mean) ** 2)))
    write_exr(os.path.join(cache_dir, tag + ".exr"), mean)
    write_exr(os.path.join(cache_dir, tag + "_variance.exr"), var_of_mean)
    with open(meta_p, "w") as f:
        json.dump({"scene": name, "spp": spp, "seed": SEED, "std_error": std_error, "width": w, "height": h,
                   "bounces": bounces, "frame": scene.frame}, f, indent=1)
    return mean, spp, std_error


def cycles_render(blend, frame, w, h, bounces, samples=None, time_limit=0.0, seed=0, denoise=False):
    """Cycles' image of a frame, at a sample count or within a time limit: (RGB image, wall seconds).
    denoise: Cycles' own OIDN denoiser on (Render > Denoise, its defaults: albedo and normal guides,
    prefilter Accurate); then (passes, wall seconds) with the denoised 'Combined', the 'Noisy Image'
    the same samples gave, and the 'Denoising Albedo' / 'Denoising Normal' guides (RGB each).  The
    time limit covers the sampling only: the denoiser runs after it."""
    sc = open_scene(blend)
    sc.render.resolution_x, sc.render.resolution_y = w, h
    configure_cycles(sc, samples or 1 << 20, bounces, seed=seed, time_limit=time_limit, threads=os.cpu_count() or 2)
    if denoise:
        sc.cycles.use_denoising = True
        sc.cycles.denoiser = "OPENIMAGEDENOISE"
        sc.view_layers[0].cycles.denoising_store_passes = True
    t0 = time.perf_counter()
    passes = render_still(sc, frame=frame)
    t = time.perf_counter() - t0
    if denoise:
        return {k: passes[k][..., :3].astype(np.float64)
                for k in ("Combined", "Noisy Image", "Denoising Albedo", "Denoising Normal")}, t
    return passes["Combined"][..., :3].astype(np.float64), t
