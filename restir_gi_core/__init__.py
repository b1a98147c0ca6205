"""restir_gi_core: a numpy + embreex renderer that converges to what Cycles converges to.

Import hierarchy (lower never imports higher; nothing here imports bpy):
``geometry, rng, sampling < scene < tracer, bsdf, camera < lights < effects < film, settings
< path_tracer < renderer``.  One frame: ``renderer.render_frame(scene, settings)``.
"""
from .scene import Camera, Instance, Light, Material, Mesh, Scene, World
from .settings import RenderSettings
from .renderer import FrameResult, RenderError, render_frame
from . import restir_gi  # noqa: F401  (history checks used by the add-on)

__all__ = ["Camera", "Instance", "Light", "Material", "Mesh", "Scene", "World", "RenderSettings",
           "FrameResult", "RenderError", "render_frame"]
__version__ = "0.1.0"
