"""Install a packaged extension zip into a bpy and render with it (run in a fresh process, in any
supported bpy: it imports nothing of the checkout).

Usage: python install_and_render.py ZIP OUT_DIR [pt|restir]   (set BLENDER_USER_RESOURCES to a scratch folder)

Renders frame 1 of the factory startup scene with the given integrator (default: the engine's own
default) through bpy.ops.render.render(animation=True), as ``blender -b -a`` does, into
OUT_DIR/pkg_0001.exr, has Blender read the EXR back (saved for display as OUT_DIR/check.png) and
prints:
  CORE_MODULE [...]   the modules of the core that rendered (the packaged one, not a checkout's)
  RENDERED <integrator> <mean of the displayed RGB, 0..1>
Any problem ends the process with a message and a non-zero exit code.
"""
import os
import sys

import bpy
import numpy as np

zip_path, out_dir = sys.argv[1], sys.argv[2]
integrator = sys.argv[3].upper() if len(sys.argv) > 3 else None
bpy.ops.wm.read_factory_settings(use_empty=False)
bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
engines = {getattr(e, "bl_idname", "") for e in bpy.types.RenderEngine.__subclasses__()}
if "RESTIR_GI" not in engines:
    sys.exit("the extension registered no RESTIR_GI engine")
sc = bpy.context.scene
sc.render.engine = "RESTIR_GI"
sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 32, 24, 100
sc.frame_start = sc.frame_end = 1
if integrator is not None:
    sc.restir_gi.integrator = integrator
sc.restir_gi.samples = 2
if hasattr(sc.render.image_settings, "media_type"):      # Blender 5.0 gates file_format on it; 4.2 has none
    sc.render.image_settings.media_type = "MULTI_LAYER_IMAGE"
sc.render.image_settings.file_format = "OPEN_EXR_MULTILAYER"
sc.render.image_settings.color_depth = "32"
sc.render.filepath = os.path.join(out_dir, "pkg_")
bpy.ops.render.render(animation=True)
exr = os.path.join(out_dir, "pkg_0001.exr")
if not os.path.exists(exr):
    sys.exit(f"no EXR written: {os.listdir(out_dir)}")
# A multilayer EXR's pixels are not exposed to Python; saving it for display makes Blender read it.
settings = sc.render.image_settings
if hasattr(settings, "media_type"):
    settings.media_type = "IMAGE"
settings.file_format, settings.color_mode, settings.color_depth = "PNG", "RGB", "8"
png = os.path.join(out_dir, "check.png")
bpy.data.images.load(exr).save_render(png, scene=sc)
shown = bpy.data.images.load(png)
px = np.array(shown.pixels[:], np.float64).reshape(-1, shown.channels)
if px.shape[0] != 32 * 24:
    sys.exit(f"the EXR holds {px.shape[0]} pixels, not 32 x 24")
print("CORE_MODULE", [m for m in sys.modules if m.endswith("restir_gi_core") and "bl_ext" in m])
print("RENDERED", sc.restir_gi.integrator, float(px[:, :3].mean()))
