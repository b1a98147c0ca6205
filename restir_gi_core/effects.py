"""The effects plan: which stages a scene calls for (the analogue of Cycles' kernel features).

Cycles ORs feature bits from the shaders, objects, lights and integrator settings a scene actually
uses and compiles only those kernels (``scene/scene.cpp`` ``update_kernel_features``); pbrt-v4's wavefront integrator runs
only the queues for material types present.  We do the same for numpy stages: the plan is derived from
the exported scene, the integrator consults it, and it is reported (stats.json ``effects``, Blender's
stats line).  ``EffectsPlan.everything()`` turns every stage on; that must not change the image, which
``tests/test_effects.py`` checks, because each stage draws its own random streams (``rng.py``) and a
stage with nothing to do contributes exactly zero.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np


@dataclass(frozen=True)
class EffectsPlan:
    analytic_lights: bool = False    # NEE towards point / spot / sun / area lights
    emitter_sampling: bool = False   # NEE towards emissive triangles (needs emissive meshes)
    world_lighting: bool = False     # environment emission (hit and NEE); needs an emitting world
    glossy: bool = False             # local shading frames, microfacet lobe evaluation and sampling
    transmission: bool = False       # refracting lobes (glass): paths cross surfaces, specular chains
    textures: bool = False           # material inputs evaluated per shading point (image textures, node trees)
    surface_detail: bool = False     # shading normals set by Normal Map / Bump nodes (needs the glossy path's frames)
    indirect: bool = False           # bounces beyond direct lighting (max_bounces > 0)
    russian_roulette: bool = False   # only useful once paths are long enough (max_bounces >= 3)
    temporal_reuse: bool = False     # ReSTIR GI / DI with a usable previous frame (animations)
    spatial_reuse: bool = False      # ReSTIR GI with spatial passes and neighbours
    direct_reuse: bool = False       # ReSTIR DI: direct light resampled (needs something that emits)
    depth_of_field: bool = False     # camera rays from points on a lens (an aperture > 0)
    alpha: bool = False              # transparent surfaces (alpha, Transparent BSDF): paths and shadow rays pass them

    @property
    def next_event(self) -> bool:
        return self.analytic_lights or self.emitter_sampling or self.world_lighting

    def names(self) -> list[str]:
        return [f.name for f in fields(self) if getattr(self, f.name)]

    def as_dict(self) -> dict:
        return asdict(self)

    def forcing(self, names) -> "EffectsPlan":
        """This plan with the named effects forced on as well."""
        unknown = set(names) - {f.name for f in fields(self)}
        if unknown:
            raise ValueError(f"unknown effects: {sorted(unknown)}")
        return EffectsPlan(**{**self.as_dict(), **{n: True for n in names}})

    @classmethod
    def everything(cls) -> "EffectsPlan":
        return cls(**{f.name: True for f in fields(cls)})

    @classmethod
    def for_scene(cls, lights, geom, materials_table, world, max_bounces: int, restir: bool = False,
                  temporal: bool = False, spatial: bool = False, camera=None, direct: bool = False) -> "EffectsPlan":
        # Constant or textured emission on a triangle some instance uses.
        has_emitters = bool(geom.count) and bool(materials_table.can_emit[geom.material].any())
        has_lights = any(max(l.strength) > 0 for l in lights)
        # Glossy only if a material that some triangle uses has a microfacet lobe.
        used = np.zeros(len(materials_table.emission), bool)
        if geom.count:
            used[np.unique(geom.material)] = True
        glossy = bool((materials_table.has_microfacet & used).any())
        transmission = bool((materials_table.transmissive & used).any())
        textures = bool(geom.count) and bool(np.isin(geom.material, list(materials_table.textured)).any())
        mapped = [m for m, inputs in materials_table.textured.items() if "normal" in inputs]
        detail = bool(geom.count) and bool(np.isin(geom.material, mapped).any())
        alpha = bool(geom.count) and bool(materials_table.transparent[geom.material].any())
        emits = has_lights or has_emitters or world.emits
        return cls(analytic_lights=has_lights, emitter_sampling=has_emitters,
                   world_lighting=world.emits, glossy=glossy or detail, transmission=transmission, textures=textures, surface_detail=detail,
                   indirect=max_bounces > 0,
                   russian_roulette=max_bounces >= 3,
                   temporal_reuse=restir and temporal and (max_bounces > 0 or (direct and emits)),
                   spatial_reuse=restir and spatial and max_bounces > 0,
                   direct_reuse=restir and direct and emits,
                   depth_of_field=camera is not None and camera.aperture_size > 0, alpha=alpha)
