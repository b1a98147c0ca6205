"""``build.py render`` runs this inside the project's bpy: open a .blend, apply the command-line
settings, render the frames with ``bpy.ops.render.render(animation=True)`` (what ``blender -b -a``
runs) through this add-on, and write one multilayer EXR per frame plus ``stats.json``.

With a "preview" path in the job it also writes the frames, tiled, as one PNG through the scene's
colour management (view transform, look, exposure), as Blender saves a render for display.  With
"denoise" the compositor runs Blender's Denoise node on the Denoising Data passes, and each EXR
holds the denoised image as its 'Composite' layer next to the noisy Combined.

Usage: python -m addon.devtools.batch_render '<json job>'  (build.py writes the job; see build.py render -h).
"""
from __future__ import annotations

import json
import os
import sys
import tempfile

import bpy
import numpy as np

from .. import engine
from ..passes import light_passes
from ..properties import to_render_settings
from .harness import ensure_addon, use_compositor_denoise


def main(job: dict) -> int:
    ensure_addon()
    try:
        bpy.ops.wm.open_mainfile(filepath=job["scene"])
    except RuntimeError as e:
        print(f"error: cannot open {job['scene']}: {str(e).strip()}", file=sys.stderr)
        return 2
    sc = bpy.context.scene
    if sc.camera is None:
        print(f"error: {os.path.basename(job['scene'])} has no camera: add one and set it as the scene camera",
              file=sys.stderr)
        return 2
    r = sc.render
    r.engine = "RESTIR_GI"
    if "frames" in job:
        sc.frame_start, sc.frame_end = job["frames"]
    if "resolution" in job:
        r.resolution_x, r.resolution_y = job["resolution"]
        r.resolution_percentage = 100
    props = sc.restir_gi
    if "samples" in job:
        props.samples = job["samples"]
    if "seed" in job:
        props.seed = job["seed"]
    if "bounces" in job:
        props.max_bounces = job["bounces"]
    if "integrator" in job:
        props.integrator = job["integrator"].upper()
    for name, value in job.get("restir", {}).items():
        setattr(props, name, value)
    if job.get("denoise"):
        use_compositor_denoise(sc)
    out = job["out"]
    if hasattr(r.image_settings, "media_type"):      # Blender 5.0 gates file_format on it; 4.2 has none
        r.image_settings.media_type = "MULTI_LAYER_IMAGE"
    r.image_settings.file_format = "OPEN_EXR_MULTILAYER"
    r.image_settings.color_depth = "32"
    r.filepath = os.path.join(out, "frame_")
    r.use_file_extension = True
    w = r.resolution_x * r.resolution_percentage // 100
    h = r.resolution_y * r.resolution_percentage // 100
    settings = to_render_settings(props, w, h, light_passes=bool(light_passes(bpy.context.view_layer))).as_dict()
    settings.update(scene=job["scene"], frame_start=sc.frame_start, frame_end=sc.frame_end)
    engine.FRAME_STATS.clear()
    engine.LAST_ERRORS.clear()
    try:
        bpy.ops.render.render(animation=True)
    except RuntimeError as e:
        print(f"error: {str(e).strip().removeprefix('Error: ')}", file=sys.stderr)
        return 1
    stats = {"settings": settings, "frames": [
        {k: f[k] for k in ("frame", "seconds", "render_seconds", "export_seconds", "stages", "rays", "rays_per_second",
                           "nonfinite", "effects", "samples", "cancelled", "warnings", "reused_temporal",
                           "reused_spatial") if k in f}
        for f in engine.FRAME_STATS]}
    with open(os.path.join(out, "stats.json"), "w") as f:
        json.dump(stats, f, indent=1)
    expected = sc.frame_end - sc.frame_start + 1
    if engine.LAST_ERRORS or len(engine.FRAME_STATS) != expected:
        msg = engine.LAST_ERRORS[-1] if engine.LAST_ERRORS else f"only {len(engine.FRAME_STATS)} of {expected} frames rendered"
        print(f"error: {msg}", file=sys.stderr)
        return 1
    if "preview" in job:
        write_preview(sc, [os.path.join(out, f"frame_{f:04d}.exr") for f in range(sc.frame_start, sc.frame_end + 1)],
                      job["preview"])
    total = sum(f["render_seconds"] for f in engine.FRAME_STATS)
    print(f"rendered {expected} frame(s) into {out} in {total:.2f} s render time "
          f"({total / expected:.2f} s per frame); stats in stats.json")
    return 0


def write_preview(scene, exrs: list, path: str, columns: int = 4, scale: int = 2):
    """The frames' Combined passes as display images (the scene's view transform and display device,
    through Blender's own image saving), each 1/scale of its size, in rows of `columns`."""
    import matplotlib.image
    s = scene.render.image_settings
    if hasattr(s, "media_type"):
        s.media_type = "IMAGE"
    s.file_format, s.color_mode, s.color_depth = "PNG", "RGB", "8"
    tiles = []
    with tempfile.TemporaryDirectory() as d:
        for i, exr in enumerate(exrs):
            img = bpy.data.images.load(exr)
            png = os.path.join(d, f"{i}.png")
            img.save_render(png, scene=scene)
            bpy.data.images.remove(img)
            tiles.append(matplotlib.image.imread(png)[::scale, ::scale, :3])
    h, w = tiles[0].shape[:2]
    rows = -(-len(tiles) // columns)
    sheet = np.ones((rows * h, min(columns, len(tiles)) * w, 3), np.float32)
    for i, t in enumerate(tiles):
        r, c = divmod(i, columns)
        sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = t
    matplotlib.image.imsave(path, sheet)


if __name__ == "__main__":
    sys.exit(main(json.loads(sys.argv[1])))
