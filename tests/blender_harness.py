"""bpy helpers shared by the add-on tests, the Cycles reference script and the study.

Rendering in background mode leaves ``Render Result`` pixels empty, so renders are written to a
multilayer EXR and read back with OpenEXR (performance reference, "Reading a render into numpy").
"""
from __future__ import annotations

import os
import sys
import tempfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES_DIR = os.path.join(ROOT, "blend_scenes")
REFERENCES_DIR = os.path.join(ROOT, "tests", "references")
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


def ensure_addon():
    import bpy
    import addon
    if not hasattr(bpy.types.Scene, "restir_gi"):
        addon.register()
    return addon


def open_scene(name_or_path: str):
    import bpy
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
    """Cycles as a light-transport reference: no denoising, adaptive sampling, clamps or Filter Glossy;
    a 1-pixel box filter; every bounce limit equal (testing reference §3.4)."""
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


def read_exr(path: str) -> dict:
    """Multilayer EXR -> {'Combined': (H, W, 4), 'Depth': (H, W, 1), ...}, top row first."""
    import OpenEXR
    out = {}
    with OpenEXR.File(path, separate_channels=True) as f:
        for part in f.parts:
            chans = part.channels
            groups = {}
            for name, ch in chans.items():
                base, _, comp = name.rpartition(".")
                groups.setdefault(base, {})[comp] = ch.pixels
            for base, comps in groups.items():
                pass_name = base.split(".")[-1] if "." in base else base
                order = [c for c in ("R", "G", "B", "A", "X", "Y", "Z", "V") if c in comps] or sorted(comps)
                out[pass_name] = np.stack([np.asarray(comps[c], np.float32) for c in order], axis=-1)
    return out


def render_still(scene, frame: int | None = None) -> dict:
    """Render the scene's current frame through bpy.ops.render.render and return its passes."""
    import bpy
    if frame is not None:
        scene.frame_set(frame)
    with tempfile.TemporaryDirectory() as d:
        configure_output(scene, os.path.join(d, "still_"))
        bpy.ops.render.render(write_still=True)
        files = [f for f in os.listdir(d) if f.endswith(".exr")]
        assert files, "the render wrote no EXR"
        return read_exr(os.path.join(d, files[0]))


def rel_mse(img: np.ndarray, ref: np.ndarray) -> float:
    """relMSE := mean((img - ref)^2) / mean(ref^2) over all pixels and RGB channels (issue definition)."""
    img = np.asarray(img, np.float64)[..., :3]
    ref = np.asarray(ref, np.float64)[..., :3]
    return float(np.mean((img - ref) ** 2) / np.mean(ref ** 2))
