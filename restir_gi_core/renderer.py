"""One frame, end to end: Scene -> flat geometry + BVH -> effects plan -> samples -> film -> passes.

``render_frame`` is the entry point the add-on (through ``history_cache.HistoryCache``) and the tests
use.  It builds the frame's RenderContext and dispatches to one integrator's sample loop,
``path_tracer.render_samples`` or ``restir_gi.render_chains``; both write the film the same way.
"""
from __future__ import annotations

import dataclasses
import functools
import time
import weakref
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from . import bsdf
from . import memory
from . import render_space
from . import shading
from . import rng as rng_mod
from . import transparency
from .effects import EffectsPlan
from .film import Film
from .history import History, frame_signature, lighting_signature
from .lights import LightSet
from .parallel import runner
from .path_tracer import render_samples
from .restir_gi import render_chains
from .scene import FLATTEN_CACHE, Scene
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
        self.origin = np.asarray(scene.origin, np.float64)    # render space (render_space.py)
        self.geom = FLATTEN_CACHE.flatten(scene)     # unchanged instances are copied from the last frame
        self.mt = bsdf.MaterialTable.from_materials(self.geom.materials)
        timer.add("flatten", time.perf_counter() - t0)
        t0 = time.perf_counter()
        # Static geometry keeps its BVH across frames (tracer.StaticGeometryCache).
        self.tracer = Tracer(self.geom, threads=settings.threads or None, static_cache=STATIC_CACHE)
        timer.add("bvh_build", time.perf_counter() - t0)
        self.runner = runner(self.tracer.threads)   # pixel chunks on all threads (parallel.py)
        t0 = time.perf_counter()
        restir = settings.integrator == "restir"
        auto = EffectsPlan.for_scene(scene.lights, self.geom, self.mt, scene.world, settings.max_bounces, restir,
                                     temporal_available, settings.restir_spatial_passes > 0 and settings.restir_neighbours > 0,
                                     scene.camera, settings.restir_di)
        self.auto_plan = auto
        self.plan = EffectsPlan.everything() if settings.force_all_effects else auto.forcing(settings.force_effects)
        self.radius = self.scene_radius(scene)     # also part of history.lighting_signature
        # Occlusion queries: through transparent surfaces where the scene has alpha.
        self.visibility = transparency.Visibility(self) if self.plan.alpha else self.tracer
        self.lights = LightSet(scene.lights, self.geom, self.mt, scene.world.color, self.radius,
                               use_lights=self.plan.analytic_lights, use_emitters=self.plan.emitter_sampling,
                               use_world=self.plan.world_lighting,
                               emission_at=functools.partial(_emission, weakref.ref(self)),
                               light_tree=settings.light_tree)
        timer.add("scene_setup", time.perf_counter() - t0)

    def scene_radius(self, scene: Scene) -> float:
        # The bounds of the float32 vertices (their float32 min and max are exact) and the lights.
        pts = [np.array([l.matrix[:3, 3] for l in scene.lights], np.float64).reshape(-1, 3)]
        if self.geom.bounds is not None:
            pts.append(self.geom.bounds)
        else:
            for v in ((self.geom.v0, self.geom.v1, self.geom.v2) if self.geom.count else ()):
                pts += [v.min(axis=0).astype(np.float64)[None], v.max(axis=0).astype(np.float64)[None]]
        allp = np.concatenate(pts)
        if len(allp) == 0:
            return 1.0
        r = 0.5 * float(np.linalg.norm(allp.max(axis=0) - allp.min(axis=0)))
        if not (np.isfinite(r) and r > 0):
            return 1.0
        # On a grid of 1/64 octave (1.1 %): the bounds come from render-space float32 vertices, whose
        # rounding changes when the origin moves (render_space.py); the radius sets light-choice
        # weights and is part of the lighting signature, so it should not change with it.
        return float(2.0 ** (np.round(np.log2(r) * 64) / 64))

    def close(self):
        """Release the BVH threads and what holds this context in a reference cycle (the alpha
        visibility), so its arrays go as soon as the last history using it does."""
        self.tracer.close()
        self.visibility = self.tracer


def _emission(ctx_ref, tri, b1, b2):
    """shading.emission through a weak reference: the light set holds this, and a strong one would
    keep every frame's context alive until the garbage collector's next full pass."""
    return shading.emission(ctx_ref(), tri, b1, b2)


def usable_lights(scene: Scene) -> Scene:
    """The scene without lights it cannot render, each named in a warning: a non-finite transform
    or strength is skipped; negative colour channels become zero (Cycles subtracts light for a
    negative strength; this engine's resampling needs non-negative targets).  The scene passed in
    is a copy (render_space.translated): the caller's lights and warnings stay as they are."""
    def name(l):
        return f"'{l.name or l.type.lower()}'"
    broken = [l for l in scene.lights if not (np.isfinite(l.matrix).all() and np.isfinite(l.strength).all())]
    negative = [l for l in scene.lights if all(l is not b for b in broken) and min(l.strength) < 0]
    if not broken and not negative:
        return scene
    warnings = list(scene.warnings)
    if broken:
        warnings.append("lights with a non-finite transform or strength are skipped: "
                        + ", ".join(name(l) for l in broken))
    if negative:
        warnings.append("negative light strength is not supported (treated as 0): "
                        + ", ".join(name(l) for l in negative))
    skip = {id(l) for l in broken}     # (the lights' own identities: their == compares arrays)
    scene.lights = [dataclasses.replace(l, strength=tuple(max(c, 0.0) for c in l.strength)) for l in scene.lights
                    if id(l) not in skip]
    scene.warnings = warnings
    return scene


def previous_context(scene: Scene, settings: RenderSettings, history: History) -> Optional[RenderContext]:
    """The render context of the frame a history read from disk was rendered in, built again from
    that frame's scene (the caller exports it), so that temporal reuse replays paths in the previous
    scene exactly as after a frame rendered in this process (History.context); a chunk on a render
    farm that starts from a shared history folder then renders what a continuous render does.
    None when `scene` is not the one the history saw (its scene or lighting signature differs: a
    file an earlier render of an edited scene left)."""
    scene = usable_lights(render_space.translated(scene, history.origin))
    ctx = RenderContext(scene, settings, StageTimer(), temporal_available=True)
    sig = frame_signature(ctx, scene)
    if sig != history.scene_signature or lighting_signature(ctx, scene) != history.lighting:
        ctx.close()
        return None
    return ctx


def render_frame(scene: Scene, settings: RenderSettings,
                 on_sample: Optional[Callable[[int, Film], None]] = None,
                 should_cancel: Optional[Callable[[], bool]] = None, history: Optional[History] = None) -> FrameResult:
    """Render one frame. on_sample(k, film) runs after every sample (progress, partial results);
    should_cancel() is polled between samples (between passes of several samples on small path-traced
    frames: path_tracer.samples_per_call): a cancelled frame keeps the samples done so far.
    history: the previous frame's ``FrameResult.history``; ReSTIR GI reuses it when it fits
    (History.usable_for).  The caller owns it: it stays valid whatever happens here, so a frame
    that raises can be rendered again with it (history_cache.HistoryCache closes it once replaced)."""
    with memory.regular_pages():
        return _render_frame(scene, settings, on_sample, should_cancel, history)


def _render_frame(scene, settings, on_sample, should_cancel, history) -> FrameResult:
    settings.validate()
    if scene.camera is None:
        raise RenderError("the scene has no camera: add one or set Scene > Camera")
    if not np.isfinite(scene.camera.matrix).all():
        raise RenderError(f"the camera '{scene.camera.name}' has a non-finite transform (NaN or Inf): "
                          "check its (and its parents') location, rotation and scale")
    timer = StageTimer()
    t_start = time.perf_counter()
    restir = settings.integrator == "restir"
    if not (restir and history is not None and history.usable_for(settings, scene.frame, scene.camera.name)):
        history = None
    # Camera-relative rendering (render_space.py): the history's origin while the camera stays near
    # it; a history from another origin is shifted into this frame's space (a copy this frame owns).
    origin = render_space.choose_origin(scene.camera, history.origin if history is not None else None)
    own_history = None
    if history is not None and not np.array_equal(origin, history.origin):
        t0 = time.perf_counter()
        history = own_history = render_space.rebased_history(history, origin, settings.threads or None)
        timer.add("history_rebase", time.perf_counter() - t0)
    scene = usable_lights(render_space.translated(scene, origin))
    ctx = RenderContext(scene, settings, timer, temporal_available=history is not None)
    film = Film(settings.width, settings.height)
    seed = rng_mod.frame_seed(settings.seed, scene.frame, settings.animated_seed)
    new_history = None
    stats_extra = {}
    try:
        if restir:
            new_history, rstats, cancelled = render_chains(ctx, scene, film, seed, history, on_sample, should_cancel,
                                                           timer)
            nonfinite = rstats.nonfinite
            stats_extra = {"reused_temporal": rstats.reused_temporal, "reused_spatial": rstats.reused_spatial,
                           "reused_temporal_direct": rstats.reused_temporal_direct,
                           "boiling_dropped": rstats.boiling_dropped, "extra_direct_paths": rstats.extra_direct_paths,
                           "fewer_direct_paths": rstats.fewer_direct_paths,
                           "replays": rstats.replays, "replays_skipped": rstats.replays_skipped}
        else:
            nonfinite, cancelled = render_samples(ctx, scene.camera, film, seed, on_sample, should_cancel, timer)
    finally:
        rng_mod.release_scrambles()
        if own_history is not None:
            own_history.close()
        if new_history is None:
            ctx.close()           # the new history keeps this frame's context alive otherwise
    seconds = time.perf_counter() - t_start
    # Render time: what the integrator took, without building the frame's geometry and BVH (export
    # happens before render_frame).  The study, the benchmark and rays_per_second all use this one.
    render_seconds = seconds - timer.seconds.get("flatten", 0.0) - timer.seconds.get("bvh_build", 0.0)
    stats = {
        "frame": int(scene.frame),
        "seconds": seconds,
        "render_seconds": render_seconds,
        "stages": {k: round(v, 6) for k, v in timer.seconds.items()},
        "rays": int(ctx.tracer.rays_traced),
        "occlusion_rays": int(ctx.tracer.occlusion_rays),
        "rays_per_second": ctx.tracer.rays_traced / max(render_seconds, 1e-9),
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
