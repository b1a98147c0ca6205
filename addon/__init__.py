"""ReSTIR GI render engine for Blender (4.2 LTS - 5.0).

Import hierarchy, one layer per line, lowest first: a module imports only modules of lower layers,
at the top of the file (tests/test_structure.py checks it).  ``restir_gi_core`` is the renderer (a
sub-package inside the extension, the top-level package in a checkout: ``_core`` finds it); it never
imports bpy or anything here.

    restir_gi_core
    _core
    passes, properties, images
    shader_nodes
    materials
    export
    engine
    ui
    devtools

``devtools`` (the batch renderer, benchmark, study and bpy test helpers that ``build.py`` runs) is
not part of the extension: ``build.py package`` ships the runtime modules above it only.
"""
import bpy

from . import engine, properties, ui


def _classes():
    return (*properties.classes, engine.RestirGIRenderEngine, *ui.classes)


def register():
    for cls in _classes():
        bpy.utils.register_class(cls)
    properties.register()
    ui.register()


def unregister():
    ui.unregister()
    properties.unregister()
    for cls in reversed(_classes()):
        bpy.utils.unregister_class(cls)
