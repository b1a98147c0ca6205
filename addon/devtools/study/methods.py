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
# time (the same seed and history), so the repeats only take the machine's timing noise out.  They
# run in rounds over all of a scene's timed renders (every row and seed), each round in its own
# random order (timing_rounds), so that a row's renders land at scattered moments of the scene's
# timing instead of side by side.  The noise is large: this shared machine switches between fast
# and slow spells of a few seconds (a one-off run of one frame 21 times: 0.135-0.226 s); with 3
# renders in two fixed-order rounds, rows of the same cost still measured up to 1.5x apart.
TIMING_REPEATS = 5


class Rerender:
    """One row's measured frame, to render again for its timing (the same seed, settings and
    history, so the same image); holds that history open until close()."""

    def __init__(self, render, history=None):
        self._render, self._history = render, history

    def seconds(self) -> float:
        r = self._render()
        if r.history is not None:
            r.history.close()
        return r.stats["render_seconds"]

    def close(self):
        if self._history is not None:
            self._history.close()
            self._history = None


def timing_rounds(timed: list, rounds: int, seed: int = 0) -> list:
    """timed: [(first render's seconds, Rerender)]; renders each one again once per round, every
    round in a new random order (seeded: the same schedule every run), and returns each one's median
    seconds over all its renders.  A fixed order would render neighbours in the list (a row's seeds)
    close together in every round, so one slow spell would reach all of them.  Closes the Rerenders."""
    secs = [[first] for first, _ in timed]
    rng = np.random.default_rng(seed)
    for _ in range(rounds):
        for i in rng.permutation(len(timed)).tolist():
            secs[i].append(timed[i][1].seconds())
    for _, again in timed:
        again.close()
    return [float(np.median(s)) for s in secs]


def median_run(runs: list, error):
    """The run of median error(run) among repeats of one render (the upper one of the middle two
    for an even count): how the study keeps one of Cycles' renders at a time limit."""
    return sorted(runs, key=error)[len(runs) // 2]


def path_trace(scene, w, h, spp, seed, bounces, again=False):
    """Our path tracer's frame; again: (frame, Rerender of it)."""
    s = RenderSettings(w, h, samples=spp, max_bounces=bounces, seed=seed)
    r = render_frame(scene, s)
    return (r, Rerender(lambda: render_frame(scene, s))) if again else r


def restir_sequence(frames, w, h, seed, bounces, again=False, **kw):
    """ReSTIR GI over consecutive frames (history carried); returns the FrameResults, and with again
    also a Rerender of the last frame (from the same history)."""
    s = RenderSettings(w, h, samples=kw.pop("samples", 1), max_bounces=bounces, integrator="restir", seed=seed, **kw)
    out, hist, rerender = [], None, None
    for i, sc in enumerate(frames):
        r = render_frame(sc, s, history=hist)
        if again and i == len(frames) - 1:
            rerender = Rerender(lambda sc=sc, prev=hist: render_frame(sc, s, history=prev), hist)
        elif hist is not None:
            hist.close()
        hist = r.history
        out.append(r)
    if hist is not None:
        hist.close()
    return (out, rerender) if again else out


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
              # The control of "ReSTIR DI + GI": its one direct-light path, without DI.
              ("ReSTIR GI 1 direct-light path", dict(restir_direct_samples=1)),
              ("ReSTIR GI uniform direct light", dict(restir_adaptive_direct=False)),
              ("ReSTIR GI radius 0.05", dict(restir_radius=0.05))]               # the default before 0.025
    return m


def chains(overrides: dict) -> int:
    """Reservoir chains (samples) per pixel of a ReSTIR variant."""
    return overrides.get("samples", 1)
