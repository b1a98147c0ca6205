"""One frame, end to end: Scene -> flat geometry + BVH -> effects plan -> samples -> film -> passes.

This is the entry point the add-on's engine calls (``addon/engine.py``) and the tests use.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from . import bsdf
from .camera import sample_rays
from .effects import EffectsPlan
from .film import Film
from .lights import LightSet
from .parallel import runner
from .path_tracer import SampleResult, trace_paths
from . import rng as rng_mod
from .scene import Scene
from .settings import RenderSettings
from .tracer import STATIC_CACHE, Tracer


class RenderError(Exception):
    """A problem with the scene or settings that the user can fix; the message says how."""


@dataclass
class StageTimer:
    seconds: dict = field(default_factory=dict)

    def add(self, name: str, dt: float):
        self.seconds[name] = self.seconds.get(name, 0.0) + dt


@dataclass
class FrameResult:
    passes: dict
    stats: dict
    film: Film
    cancelled: bool = False
    history: object = None   # ReSTIR GI state for the next frame (pass it back in)


class RenderContext:
    """What the integrators read: geometry, tracer, materials, lights, plan, settings."""

    def __init__(self, scene: Scene, settings: RenderSettings, timer: StageTimer, temporal_available: bool = False):
        t0 = time.perf_counter()
        self.settings = settings
        self.geom = scene.flatten()
        self.mt = bsdf.MaterialTable.from_materials(self.geom.materials)
        timer.add("flatten", time.perf_counter() - t0)
        t0 = time.perf_counter()
        # Static geometry keeps its BVH across frames (tracer.StaticGeometryCache).
        self.tracer = Tracer(self.geom, threads=settings.threads or None, static_cache=STATIC_CACHE)
        timer.add("bvh_build", time.perf_counter() - t0)
        self.runner = runner(self.tracer.threads)   # pixel chunks on all threads (parallel.py)
        restir = settings.integrator == "restir"
        auto = EffectsPlan.for_scene(scene.lights, self.geom, self.mt, scene.world, settings.max_bounces, restir,
                                     temporal_available, settings.restir_spatial_passes > 0 and settings.restir_neighbours > 0)
        self.auto_plan = auto
        self.plan = EffectsPlan.everything() if settings.force_all_effects else auto.forcing(settings.force_effects)
        self.radius = self.scene_radius(scene)     # also part of path_record.lighting_signature
        self.lights = LightSet(scene.lights, self.geom, self.mt, scene.world.color, self.radius,
                               use_lights=self.plan.analytic_lights, use_emitters=self.plan.emitter_sampling,
                               use_world=self.plan.world_lighting)

    def scene_radius(self, scene: Scene) -> float:
        pts = [self.geom.v0, self.geom.v1, self.geom.v2] if self.geom.count else []
        pts = [p.astype(np.float64) for p in pts] + [np.array([l.matrix[:3, 3] for l in scene.lights]).reshape(-1, 3)]
        allp = np.concatenate(pts) if pts else np.zeros((1, 3))
        if len(allp) == 0:
            return 1.0
        r = 0.5 * float(np.linalg.norm(allp.max(axis=0) - allp.min(axis=0)))
        return r if np.isfinite(r) and r > 0 else 1.0

    def close(self):
        self.tracer.close()


def render_frame(scene: Scene, settings: RenderSettings,
                 on_sample: Optional[Callable[[int, Film], None]] = None,
                 should_cancel: Optional[Callable[[], bool]] = None, history=None) -> FrameResult:
    """Render one frame. on_sample(k, film) runs after every sample (progress, partial results);
    should_cancel() is polled between samples: a cancelled frame keeps the samples done so far.
    history: the previous frame's ``FrameResult.history`` (ReSTIR GI reuses it when it fits)."""
    settings.validate()
    if scene.camera is None:
        raise RenderError("the scene has no camera: add one or set Scene > Camera")
    from .restir_gi import history_usable, render_chains
    timer = StageTimer()
    t_start = time.perf_counter()
    restir = settings.integrator == "restir"
    temporal = restir and history_usable(history, settings, scene.frame, getattr(scene.camera, "name", ""))
    ctx = RenderContext(scene, settings, timer, temporal)
    film = Film(settings.width, settings.height)
    seed = rng_mod.frame_seed(settings.seed, scene.frame, settings.animated_seed)
    nonfinite = 0
    cancelled = False
    new_history = None
    stats_extra = {}
    try:
        if restir:
            new_history, rstats, cancelled = render_chains(ctx, scene, settings, film, seed, history,
                                                           on_sample, should_cancel, timer)
            nonfinite += rstats.nonfinite
            stats_extra = {"reused_temporal": rstats.reused_temporal, "reused_spatial": rstats.reused_spatial,
                           "replays": rstats.replays, "replays_skipped": rstats.replays_skipped}
        phase = None if restir else rng_mod.pixel_phase(seed, settings.width * settings.height)
        for k in range(0 if restir else settings.samples):
            if should_cancel is not None and should_cancel():
                cancelled = True
                break
            t0 = time.perf_counter()
            keys, rays = sample_rays(scene.camera, settings, seed, k)
            # The first vertex's light choice is stratified over the pixel's samples (rng.stratum).
            u0 = rng_mod.stratum(phase, k, settings.samples)
            timer.add("camera_rays", time.perf_counter() - t0)
            t0 = time.perf_counter()
            res = SampleResult.concat(ctx.runner.map(
                lambda a, b: trace_paths(ctx, rays.rows(a, b), keys[a:b], light_u0=u0[a:b]), len(keys)))
            timer.add("path_tracing", time.perf_counter() - t0)
            nonfinite += res.nonfinite
            film.add(res.radiance, res.alpha, res.depth, res.normal)
            if on_sample is not None:
                on_sample(k + 1, film)
    finally:
        if history is not None and history is not new_history:
            history.close()       # the previous frame's context and tracer are no longer needed
        if new_history is None:
            ctx.close()           # the history keeps this frame's context alive otherwise
    seconds = time.perf_counter() - t_start
    stats = {
        "frame": int(scene.frame),
        "seconds": seconds,
        "stages": {k: round(v, 6) for k, v in timer.seconds.items()},
        "rays": int(ctx.tracer.rays_traced),
        "rays_per_second": ctx.tracer.rays_traced / max(sum(v for k, v in timer.seconds.items()
                                                            if k not in ("flatten", "bvh_build")), 1e-9),
        "nonfinite": int(nonfinite),
        "effects": ctx.plan.names(),
        "samples": film.samples,
        "triangles": int(ctx.geom.count),
        "bvh_static_triangles": int(ctx.tracer.static_triangles),
        "bvh_static_reused": bool(ctx.tracer.static_reused),
        "dropped_triangles": int(ctx.geom.dropped),
        "warnings": list(scene.warnings) + ([f"{ctx.geom.dropped} degenerate triangles skipped"]
                                            if ctx.geom.dropped else []),
        **stats_extra,
    }
    return FrameResult(film.passes(), stats, film, cancelled, new_history)
