"""restir_gi_core: a numpy + embreex renderer that converges to what Cycles converges to.

Import hierarchy (lower never imports higher; nothing here imports bpy):
``geometry, rng, sampling, parallel < scene < tracer, bsdf, camera < lights < effects < film,
settings < path_tracer, path_record < reservoir, resampling, gbuffer < restir_gi, temporal_reuse, spatial_reuse,
history_io < renderer`` (restir_gi and the two reuse passes import each other inside functions).
One frame: ``renderer.render_frame(scene, settings)``.
"""
from .scene import Camera, Instance, Light, Material, Mesh, Scene, World
from .settings import RenderSettings
from .renderer import FrameResult, RenderError, render_frame
from . import restir_gi  # noqa: F401  (history checks used by the add-on)

__all__ = ["Camera", "Instance", "Light", "Material", "Mesh", "Scene", "World", "RenderSettings",
           "FrameResult", "RenderError", "render_frame"]
__version__ = "0.1.0"
