"""Install a packaged extension zip into bpy and render one frame with it (run in a fresh process).

Usage: python install_and_render.py ZIP OUT_DIR   (set BLENDER_USER_RESOURCES to a scratch folder)
Prints RENDERED <mean> on success.
"""
import os
import sys

import bpy
import numpy as np

zip_path, out_dir = sys.argv[1], sys.argv[2]
bpy.ops.wm.read_factory_settings(use_empty=False)
bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
assert "RESTIR_GI" in {getattr(e, "bl_idname", "") for e in bpy.types.RenderEngine.__subclasses__()}, "engine not registered"
sc = bpy.context.scene
sc.render.engine = "RESTIR_GI"
sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 32, 24, 100
sc.restir_gi.samples = 2
sc.render.image_settings.media_type = "MULTI_LAYER_IMAGE"
sc.render.image_settings.file_format = "OPEN_EXR_MULTILAYER"
sc.render.filepath = os.path.join(out_dir, "pkg_")
bpy.ops.render.render(write_still=True)
exr = [f for f in os.listdir(out_dir) if f.startswith("pkg_") and f.endswith(".exr")]
import OpenEXR
with OpenEXR.File(os.path.join(out_dir, exr[0])) as f:
    px = np.concatenate([np.asarray(c.pixels, np.float64).ravel() for p in f.parts for c in p.channels.values()
                         if "Combined" in p.name()])
mod = [m for m in sys.modules if m.endswith("restir_gi_core") and "bl_ext" in m]
print("CORE_MODULE", mod)
print("RENDERED", float(px.mean()))
