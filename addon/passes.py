"""The one list of render passes this engine writes (Cycles' names and channel layouts)."""

# name, channels, channel ids, type, integrators that write it
RENDER_PASSES = (
    ("Combined",         4, "RGBA", "COLOR",  ("PT", "RESTIR")),
    ("Depth",            1, "Z",    "VALUE",  ("PT", "RESTIR")),
    ("Normal",           3, "XYZ",  "VECTOR", ("PT", "RESTIR")),
    ("Diffuse Direct",   3, "RGB",  "COLOR",  ("RESTIR",)),
    ("Diffuse Indirect", 3, "RGB",  "COLOR",  ("RESTIR",)),
    ("Diffuse Color",    3, "RGB",  "COLOR",  ("RESTIR",)),
    ("ReSTIR M",         1, "X",    "VALUE",  ("RESTIR",)),
    ("ReSTIR Reused",    1, "X",    "VALUE",  ("RESTIR",)),
)


def passes_for(integrator: str):
    return [p for p in RENDER_PASSES if integrator in p[4]]


def register_passes(engine, scene, view_layer):
    integrator = scene.restir_gi.integrator if hasattr(scene, "restir_gi") else "RESTIR"
    for name, channels, chan_id, kind, _ in passes_for(integrator):
        engine.register_pass(scene, view_layer, name, channels, chan_id, kind)
