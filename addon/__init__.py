"""ReSTIR GI render engine for Blender (4.2 LTS - 5.0).

Import hierarchy, lowest first (a module imports only those before it; ``restir_gi_core`` never
imports bpy or anything here): ``_core < passes < properties < materials < export < engine < ui``.
"""
import bpy

from . import engine, properties, ui


def _classes():
    return (*properties.classes, engine.RestirGIRenderEngine, *ui.classes)


def register():
    for cls in _classes():
        bpy.utils.register_class(cls)
    ui.register()


def unregister():
    ui.unregister()
    for cls in reversed(_classes()):
        bpy.utils.unregister_class(cls)
