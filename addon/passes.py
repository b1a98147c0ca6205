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


# The Light passes a view layer enables with Cycles' flags (View Layer > Passes > Light > Diffuse).
LIGHT_PASS_FLAGS = {"Diffuse Direct": "use_pass_diffuse_direct", "Diffuse Indirect": "use_pass_diffuse_indirect",
                    "Diffuse Color": "use_pass_diffuse_color"}


def light_passes(view_layer) -> set:
    """The Light passes the view layer enables (None: every one)."""
    return {n for n, flag in LIGHT_PASS_FLAGS.items() if view_layer is None or getattr(view_layer, flag, False)}


def passes_for(integrator: str, denoising: bool = False, light=None):
    """The passes an integrator writes; light: the enabled Light passes (None: all)."""
    return [p for p in RENDER_PASSES + (DENOISING_PASSES if denoising else ()) if integrator in p[4]
            and (light is None or p[0] not in LIGHT_PASS_FLAGS or p[0] in light)]


def register_passes(engine, scene, view_layer):
    props = getattr(scene, "restir_gi", None)
    integrator = props.integrator if props is not None else "RESTIR"
    denoising = bool(props.use_denoising_passes) if props is not None else False
    for name, channels, chan_id, kind, _ in passes_for(integrator, denoising, light_passes(view_layer)):
        engine.register_pass(scene, view_layer, name, channels, chan_id, kind)
