"""restir_gi_core: a numpy + embreex renderer that converges to what Cycles converges to.

Import hierarchy, one layer per line, lowest first: a module imports only modules of lower layers,
at the top of the file (tests/test_structure.py checks it).  Nothing here imports bpy.

    geometry, rng, sampling, parallel, memory, settings, effects, textures, microfacet_lut, procedural, boiling_filter, chunk_plan
    direct_allocation
    nodes, microfacet, light_tree
    sheen
    closures, layering, microfacet_tables
    scene
    tracer, bsdf, camera, film
    path_record, shading, lights
    transparency, denoising
    path_tracer
    gbuffer
    reservoir, resampling, shift
    history
    temporal_reuse, spatial_reuse
    restir_di
    restir_gi, render_space
    renderer
    history_io
    history_cache

One frame: ``renderer.render_frame(scene, settings)`` builds the frame's geometry, BVH, lights and
effects plan (``RenderContext``) and runs one integrator: ``path_tracer.render_samples`` or
``restir_gi.render_chains`` (initial candidates -> ``temporal_reuse`` -> ``spatial_reuse`` ->
shading), which write ``film.Film``.  It renders in a camera-relative space (``render_space``).  Across the frames of an animation,
``history_cache.HistoryCache`` owns the ReSTIR GI history; ``chunk_plan`` splits an animation into
render-farm tasks that warm up.
"""
from .scene import Camera, Instance, Light, Material, Mesh, Scene, World
from .settings import RenderSettings
from .renderer import FrameResult, RenderError, render_frame
from .history_cache import HistoryCache
from . import closures, memory, nodes, textures  # noqa: F401  (what the add-on uses besides the names below)

__all__ = ["Camera", "Instance", "Light", "Material", "Mesh", "Scene", "World", "RenderSettings",
           "FrameResult", "RenderError", "render_frame", "HistoryCache"]
__version__ = "0.1.0"
