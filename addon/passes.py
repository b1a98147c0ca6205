"""The one list of render passes this engine writes (Cycles' names and channel layouts)."""

# name, channels, channel ids, type
RENDER_PASSES = (
    ("Combined", 4, "RGBA", "COLOR"),
    ("Depth",    1, "Z",    "VALUE"),
    ("Normal",   3, "XYZ",  "VECTOR"),
)


def register_passes(engine, scene, view_layer):
    for name, channels, chan_id, kind in RENDER_PASSES:
        engine.register_pass(scene, view_layer, name, channels, chan_id, kind)
