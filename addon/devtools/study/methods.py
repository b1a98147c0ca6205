"""The methods the study compares, and the scenes it renders them on."""
from __future__ import annotations

import os
import time

import bpy
import numpy as np
from restir_gi_core import RenderSettings, render_frame

from ...export import export_scene
from ..harness import ROOT, ensure_addon

SCENES = ("cornell_box", "sun_room", "animation", "features", "many_lights")
EXPORT_SECONDS = {}   # scene name -> median export seconds per frame (reported apart from render time)


def scene_path(name_or_path: str) -> str:
    if name_or_path.endswith(".blend"):
        return os.path.abspath(name_or_path)
    return os.path.join(ROOT, "blend_scenes", name_or_path + ".blend")


def scene_order(rows) -> list:
    """The scenes of study rows, the bundled ones first in their usual order."""
    return sorted({r["scene"] for r in rows}, key=lambda s: SCENES.index(s) if s in SCENES else 99)


def export_frames(path: str, frames) -> list:
    """The core Scene of each frame of a .blend, exported through the add-on."""
    ensure_addon()
    bpy.ops.wm.open_mainfile(filepath=path)
    sc = bpy.context.scene
    out, secs = [], []
    for f in frames:
        sc.frame_set(f)
        t0 = time.perf_counter()
        cs = export_scene(bpy.context.evaluated_depsgraph_get())
        secs.append(time.perf_counter() - t0)
        cs.frame = f
        out.append(cs)
    EXPORT_SECONDS[os.path.splitext(os.path.basename(path))[0]] = float(np.median(secs))
    return out


def pt_budgets(quick: bool) -> list:
    return [1, 2, 4, 8] if quick else [1, 2, 4, 8, 16]


# Renders of the measured frame whose median render_seconds the study reports: the same image each
# time (the same seed and history), so the repeats only take the machine's timing noise out (one
# render of the first ReSTIR row measured up to 1.7x the time of another row of the same cost).
TIMING_REPEATS = 3


def _timed(render, repeats: int):
    """The first of `repeats` renders, its render_seconds the median of all of theirs."""
    r = render()
    secs = [r.stats["render_seconds"]]
    for _ in range(repeats - 1):
        again = render()
        secs.append(again.stats["render_seconds"])
        if again.history is not None:
            again.history.close()
    r.stats["render_seconds_runs"] = secs
    r.stats["render_seconds"] = float(np.median(secs))
    return r


def path_trace(scene, w, h, spp, seed, bounces, repeats=1):
    return _timed(lambda: render_frame(scene, RenderSettings(w, h, samples=spp, max_bounces=bounces, seed=seed)),
                  repeats)


def restir_sequence(frames, w, h, seed, bounces, repeats=1, **kw) -> list:
    """ReSTIR GI over consecutive frames (history carried); returns the FrameResults.  repeats: the
    last frame rendered that many times from the same history (_timed)."""
    s = RenderSettings(w, h, samples=kw.pop("samples", 1), max_bounces=bounces, integrator="restir", seed=seed, **kw)
    out, hist = [], None
    for i, sc in enumerate(frames):
        last = i == len(frames) - 1
        r = _timed(lambda: render_frame(sc, s, history=hist), repeats if last else 1)
        if hist is not None:
            hist.close()
        hist = r.history
        out.append(r)
    if hist is not None:
        hist.close()
    return out


# ReSTIR DI replaces the share of the first direct-light camera path only, so its rows keep that one.
DI = dict(restir_di=True, restir_direct_samples=1)
DENOISED = ("ReSTIR GI + OIDN", "Cycles + OIDN (equal time)")   # rows denoised by OIDN (denoise.py)


def restir_variants(quick: bool) -> list:
    """(label, RenderSettings overrides) of the ReSTIR variants.  DI on/off x GI reuse on/off:
    "ReSTIR GI" (GI reuse, DI off), "ReSTIR DI + GI", "ReSTIR DI only" and "ReSTIR GI initial only"
    (no reuse).  DI's temporal reuse runs only where GI's does (both need a history, which
    restir_temporal gates: History.usable_for), so "ReSTIR DI only" reuses light samples through
    DI's spatial pass (restir_di_spatial_passes=1) with GI's temporal and spatial reuse off.
    "ReSTIR GI + OIDN" is "ReSTIR GI" with the Denoising Data passes, denoised by OIDN afterwards."""
    m = [("ReSTIR GI", dict()),
         ("ReSTIR GI biased", dict(restir_unbiased=False)),
         ("ReSTIR GI initial only", dict(restir_temporal=False, restir_spatial_passes=0)),
         ("ReSTIR GI temporal only", dict(restir_spatial_passes=0)),
         ("ReSTIR GI spatial only", dict(restir_temporal=False)),
         ("ReSTIR DI + GI", dict(DI)),
         ("ReSTIR DI only", dict(DI, restir_temporal=False, restir_spatial_passes=0, restir_di_spatial_passes=1)),
         ("ReSTIR GI + OIDN", dict(denoising_passes=True))]
    if not quick:
        m += [("ReSTIR GI M cap 5", dict(restir_m_cap=5)), ("ReSTIR GI 1 spatial pass", dict(restir_spatial_passes=1)),
              ("ReSTIR GI boiling filter", dict(restir_boiling_filter=0.2)),     # RTXDI's default strength
              ("ReSTIR GI 8 direct-light paths", dict(restir_direct_samples=8)),
              ("ReSTIR GI uniform direct light", dict(restir_adaptive_direct=False))]
    return m


def chains(overrides: dict) -> int:
    """Reservoir chains (samples) per pixel of a ReSTIR variant."""
    return overrides.get("samples", 1)
