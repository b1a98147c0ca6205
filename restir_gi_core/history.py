"""What one frame of ReSTIR GI leaves for the next, and whether the next frame may use it.

``History`` holds the temporal reservoirs and G-buffer of every chain, the frame's geometry and
tracer (visibility in the previous frame's own scene) and its render context (suffix replays in the
previous scene).  The signatures tell the temporal pass what changed between the two frames, and
``instance_maps`` pairs the instances of two frames.  ``history_cache.HistoryCache`` owns histories
between frames; ``history_io`` keeps them on disk.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from . import nodes
from .gbuffer import GBuffer
from .reservoir import Reservoirs


@dataclass
class ChainState:
    """One reservoir chain's frame: its G-buffer and its temporal-pass reservoirs (the history)."""
    gbuf: GBuffer
    temporal: Reservoirs
    radius: np.ndarray     # (N,) adaptive spatial radius in pixels
    direct: object = None  # restir_di.LightReservoirs after temporal reuse (ReSTIR DI), or None
    # (N,) float32 variance of one direct-light path per pixel (direct_allocation.py), or None
    direct_variance: object = None


@dataclass
class History:
    """What one frame leaves for the next: reservoirs and G-buffers per chain, the geometry (and its
    tracer, for visibility in the previous frame) and the camera."""
    key: tuple             # RenderSettings.history_key() of the frame
    frame: int
    camera: object
    camera_name: str
    geom: object
    tracer: object
    inst_keys: list
    chains: list
    scene_signature: bytes
    stale: bool = False   # the scene changed since the stored L_o were last replayed
    context: object = None  # the previous frame's RenderContext (replays in the previous scene); None from disk
    lighting: bytes | None = None  # lighting_signature of that frame
    origin: np.ndarray = None      # world position of the frame's render-space origin (render_space.py)
    # ReSTIR DI across changes of light strength or colour (restir_di.Relight): the lighting
    # signature without the lights' strengths, and each analytic light entry's scene-light index and
    # stored radiance (restir_di.stored_radiance) in that frame.
    light_layout: bytes | None = None
    light_sources: np.ndarray = None
    light_radiance: np.ndarray = None

    def __post_init__(self):
        self.origin = np.zeros(3) if self.origin is None else np.asarray(self.origin, np.float64).reshape(3)

    def usable_for(self, settings, frame: int, camera_name: str) -> bool:
        """May a frame rendered with `settings` reuse this history?  Only the next frame, through the
        same camera (a change of camera is a cut), with the settings that shape the reservoirs."""
        return (settings.restir_temporal and self.key == settings.history_key() and self.frame == frame - 1
                and self.camera_name == camera_name)

    def close(self):
        """Release the tracers (their thread pools); the history is unusable afterwards."""
        if self.context is not None:
            self.context.close()
            self.context = None
        if self.tracer is not None:
            self.tracer.close()
            self.tracer = None

    @property
    def closed(self) -> bool:
        return self.tracer is None


def scene_signature(geom, lights, world, instances=None) -> bytes:
    """Changes whenever geometry, materials or lights change (a static scene needs no L_o replay).
    instances and lights: as exported (Scene.world_instances, world_lights), so that moving the
    render-space origin (render_space.py) is no change; without instances, the triangles are hashed."""
    h = hashlib.sha1()
    if instances is not None and geom.inst_content is not None and len(instances) == len(geom.inst_content):
        for content, inst in zip(geom.inst_content, instances):
            h.update(content or b"-")
            h.update(np.asarray(inst.matrix, np.float64).tobytes())
    else:
        for a in (geom.v0, geom.v1, geom.v2, geom.material):
            h.update(np.ascontiguousarray(a).tobytes())
    for l in lights:
        h.update(np.asarray(l.matrix).tobytes())
        h.update(np.asarray(l.strength).tobytes())
    h.update(np.asarray(world.color, float).tobytes())
    return h.digest()


def frame_signature(ctx, scene) -> bytes:
    """scene_signature of a frame as its render context sees it: the exported lights and instance
    transforms (Scene.world_lights / world_instances; a new render-space origin is no change)."""
    return scene_signature(ctx.geom, scene.world_lights if scene.world_lights is not None else scene.lights,
                           scene.world, scene.world_instances)


def lighting_signature(ctx, scene, strengths: bool = True) -> bytes:
    """Everything besides geometry that a path's course depends on: lights (all their parameters),
    the world, material values, the effects plan, the bounce limit and the scene radius (which sets
    the light-choice weights).  strengths=False leaves out the lights' strengths (colour and power):
    what ReSTIR DI's samples may be re-weighted across (restir_di.Relight)."""
    h = hashlib.sha1()
    lights = scene.world_lights if getattr(scene, "world_lights", None) is not None else scene.lights
    for l in lights:
        h.update(repr((l.type, l.strength if strengths else None, l.radius, l.spot_size, l.spot_blend, l.angle,
                       l.shape, l.size, l.size_y, l.spread, l.normalize, l.visible_camera)).encode())
        h.update(np.asarray(l.matrix, np.float64).tobytes())   # as exported: a new origin is no change
    h.update(np.asarray(scene.world.color, np.float64).tobytes())
    h.update(ctx.mt.signature())
    for img in getattr(ctx.geom, "images", []):
        h.update(img.digest)
    p = ctx.plan
    h.update(repr((p.analytic_lights, p.emitter_sampling, p.world_lighting, p.glossy, p.indirect,
                   p.russian_roulette, ctx.settings.max_bounces,
                   ctx.settings.transmission_bounces, ctx.settings.caustics_reflective,
                   ctx.settings.caustics_refractive, ctx.settings.clamp_direct, ctx.settings.clamp_indirect,
                   ctx.settings.filter_glossy)).encode())
    # Six digits: the radius comes from float32 render-space bounds, whose rounding changes when
    # the origin moves (render_space.py) though the scene did not.
    h.update(f"{ctx.radius:.6g}".encode())
    return h.digest()


def instance_keys(instances) -> list:
    """Identity of each instance across frames: (name, persistent id, occurrence of that pair)."""
    seen = {}
    keys = []
    for i in instances:
        k = (i.name, tuple(i.persistent_id))
        seen[k] = seen.get(k, -1) + 1
        keys.append(k + (seen[k],))
    return keys


def instance_maps(prev_keys, cur_keys, prev_geom, cur_geom):
    """cur instance -> prev instance and back, for instances present in both with the same topology."""
    where = {k: i for i, k in enumerate(prev_keys)}
    c2p = np.full(len(cur_keys), -1, np.int64)
    p2c = np.full(len(prev_keys), -1, np.int64)
    for ci, k in enumerate(cur_keys):
        pi = where.get(k)
        if pi is not None and prev_geom.inst_tri_count[pi] == cur_geom.inst_tri_count[ci]:
            c2p[ci] = pi
            p2c[pi] = ci
    return c2p, p2c
