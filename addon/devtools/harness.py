"""bpy helpers shared by the add-on tests, the Cycles reference script, the study and the benchmark.

Rendering in background mode leaves the ``Render Result`` pixels empty, so renders are written to a
multilayer EXR and read back (images.read_exr).
"""
from __future__ import annotations

import os
import tempfile

import addon
import bpy

from .images import read_exr

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCENES_DIR = os.path.join(ROOT, "blend_scenes")
REFERENCES_DIR = os.path.join(ROOT, "tests", "references")


def ensure_addon():
    """The add-on, registered (once per process)."""
    if not hasattr(bpy.types.Scene, "restir_gi"):
        addon.register()
    return addon


def open_scene(name_or_path: str):
    """Open a bundled scene by name, or any .blend by path; returns its scene."""
    ensure_addon()
    path = name_or_path if name_or_path.endswith(".blend") else os.path.join(SCENES_DIR, name_or_path + ".blend")
    bpy.ops.wm.open_mainfile(filepath=path)
    return bpy.context.scene


def configure_output(scene, path_prefix: str):
    r = scene.render
    if hasattr(r.image_settings, "media_type"):      # Blender 5.0 gates file_format on it; 4.2 has none
        r.image_settings.media_type = "MULTI_LAYER_IMAGE"
    r.image_settings.file_format = "OPEN_EXR_MULTILAYER"
    r.image_settings.color_depth = "32"
    r.filepath = path_prefix
    r.resolution_percentage = 100


def configure_cycles(scene, samples: int, bounces: int, seed: int = 0, time_limit: float = 0.0, threads: int = 0):
    """Cycles as a light-transport reference: no denoising, adaptive sampling, clamps, light threshold
    or Filter Glossy; a 1-pixel box filter; every bounce limit equal to ours."""
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device = "CPU"
    c.samples = samples
    c.use_denoising = False
    c.use_adaptive_sampling = False
    c.sample_clamp_direct = 0.0
    c.sample_clamp_indirect = 0.0
    c.blur_glossy = 0.0
    c.caustics_reflective = True
    c.caustics_refractive = True
    c.light_sampling_threshold = 0.0
    c.pixel_filter_type = "BOX"
    c.filter_width = 1.0
    c.max_bounces = bounces
    c.diffuse_bounces = bounces
    c.glossy_bounces = bounces
    c.transmission_bounces = bounces
    c.volume_bounces = bounces
    c.transparent_max_bounces = max(bounces, 8)
    c.seed = seed
    c.use_animated_seed = False
    c.time_limit = time_limit
    scene.render.film_transparent = False
    if threads:
        scene.render.threads_mode = "FIXED"
        scene.render.threads = threads


def use_compositor_denoise(scene):
    """The compositor as Render Layers -> Denoise (Image, Denoising Normal, Denoising Albedo) ->
    output, with this engine's Denoising Data on: Blender then writes the denoised image as the
    'Composite' layer of a multilayer EXR.  Blender 5.0 keeps the compositor in a node group
    (scene.compositing_node_group); 4.x in scene.node_tree with a Composite node."""
    scene.restir_gi.use_denoising_passes = True
    if hasattr(scene, "compositing_node_group"):
        ng = bpy.data.node_groups.new("Denoise", "CompositorNodeTree")
        scene.compositing_node_group = ng
        out = ng.nodes.new("NodeGroupOutput")
        ng.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
        target = out.inputs[0]
    else:
        scene.use_nodes = True
        ng = scene.node_tree
        ng.nodes.clear()
        target = ng.nodes.new("CompositorNodeComposite").inputs["Image"]
    rl = ng.nodes.new("CompositorNodeRLayers")
    rl.scene = scene
    dn = ng.nodes.new("CompositorNodeDenoise")
    scene.render.use_compositing = True
    # The passes exist once the engine has registered them (Denoising Data is on now).
    scene.view_layers.update()
    for src, dst in (("Image", "Image"), ("Denoising Normal", "Normal"), ("Denoising Albedo", "Albedo")):
        sock = rl.outputs.get(src)
        if sock is None:
            raise RuntimeError(f"the Render Layers node has no '{src}' output")
        ng.links.new(sock, dn.inputs[dst])
    ng.links.new(dn.outputs[0], target)


def render_still(scene, frame: int | None = None) -> dict:
    """Render the scene's current frame through bpy.ops.render.render and return its passes."""
    if frame is not None:
        scene.frame_set(frame)
    with tempfile.TemporaryDirectory() as d:
        configure_output(scene, os.path.join(d, "still_"))
        bpy.ops.render.render(write_still=True)
        files = [f for f in os.listdir(d) if f.endswith(".exr")]
        if not files:
            raise RuntimeError("the render wrote no EXR")
        return read_exr(os.path.join(d, files[0]))
