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
# With Denoising Data on (Cycles' View Layer > Passes > Data > Denoising Data): the Denoise node's inputs.
DENOISING_PASSES = (
    ("Denoising Normal", 3, "XYZ",  "VECTOR", ("PT", "RESTIR")),
    ("Denoising Albedo", 3, "RGB",  "COLOR",  ("PT", "RESTIR")),
)


def passes_for(integrator: str, denoising: bool = False):
    return [p for p in RENDER_PASSES + (DENOISING_PASSES if denoising else ()) if integrator in p[4]]


def register_passes(engine, scene, view_layer):
    props = getattr(scene, "restir_gi", None)
    integrator = props.integrator if props is not None else "RESTIR"
    denoising = bool(props.use_denoising_passes) if props is not None else False
    for name, channels, chan_id, kind, _ in passes_for(integrator, denoising):
        engine.register_pass(scene, view_layer, name, channels, chan_id, kind)
