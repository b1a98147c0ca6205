"""Install a packaged extension zip into bpy and render one frame with it (run in a fresh process).

Usage: python install_and_render.py ZIP OUT_DIR   (set BLENDER_USER_RESOURCES to a scratch folder)
Writes OUT_DIR/pkg_####.exr and prints the modules of the core that rendered it (CORE_MODULE ...).
"""
import os
import sys

import bpy

zip_path, out_dir = sys.argv[1], sys.argv[2]
bpy.ops.wm.read_factory_settings(use_empty=False)
bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
engines = {getattr(e, "bl_idname", "") for e in bpy.types.RenderEngine.__subclasses__()}
if "RESTIR_GI" not in engines:
    sys.exit("the extension registered no RESTIR_GI engine")
sc = bpy.context.scene
sc.render.engine = "RESTIR_GI"
sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 32, 24, 100
sc.restir_gi.samples = 2
if hasattr(sc.render.image_settings, "media_type"):      # Blender 5.0 gates file_format on it; 4.2 has none
    sc.render.image_settings.media_type = "MULTI_LAYER_IMAGE"
sc.render.image_settings.file_format = "OPEN_EXR_MULTILAYER"
sc.render.filepath = os.path.join(out_dir, "pkg_")
bpy.ops.render.render(write_still=True)
print("CORE_MODULE", [m for m in sys.modules if m.endswith("restir_gi_core") and "bl_ext" in m])
