"""Textured material inputs against Cycles.

Every supported node, image format, colour space, alpha mode, interpolation and extension gets a
tile of one orthographic render whose surfaces only emit, so each tile shows the node's value
directly; our path tracer and Cycles render the same file and every tile must agree.  Then files
on disk (UDIM tiles, an image sequence), and textured BSDF inputs lit by a sun, which take the
textured lobes through light sampling and bounces, with both integrators.
"""
import fcntl
import json
import math
import os

import bpy
import numpy as np
import pytest

from addon.devtools import harness as bh
from addon.devtools.images import rel_mse

pytestmark = [pytest.mark.bpy, pytest.mark.slow]

TILE = 24          # pixels per tile
COLUMNS = 10
SPP = 128


def pattern(w, h, seed):
    """RGBA texels with colour gradients, a checker and an alpha ramp (values in 0..1)."""
    y, x = np.mgrid[0:h, 0:w]
    r = np.random.default_rng(seed).random((h, w))
    return np.stack([x / (w - 1), y / (h - 1), 0.15 + 0.7 * ((x + y) % 2) * r, 0.2 + 0.8 * x / (w - 1)],
                    axis=-1).astype(np.float32)


def new_image(name, w=8, h=6, float_buffer=False, colorspace="sRGB", alpha_mode="STRAIGHT", seed=0, muted=0.0):
    img = bpy.data.images.new(name, w, h, alpha=True, float_buffer=float_buffer)
    img.colorspace_settings.name = colorspace      # before the pixels: a generated image regenerates on change
    img.alpha_mode = alpha_mode
    px = pattern(w, h, seed)
    if muted:
        # Colours in a band around 0.55: converted from a wide-gamut or log space they stay positive
        # (our emission is never negative, where Cycles' may be).
        px[..., :3] = 0.55 - muted / 2 + muted * px[..., :3]
    img.pixels.foreach_set(px.ravel())
    img.pack()
    return img


def tex(nt, img, interpolation="Linear", extension="REPEAT", vector=None):
    t = nt.nodes.new("ShaderNodeTexImage")
    t.image, t.interpolation, t.extension = img, interpolation, extension
    if vector is not None:
        nt.links.new(vector, t.inputs["Vector"])
    return t


def mapping(nt, kind="POINT", scale=(2.5, 1.7, 1.0), location=(0.2, -0.3, 0.0), rotation=(0.0, 0.0, 0.4),
            uv_map=None):
    if uv_map is None:
        src = nt.nodes.new("ShaderNodeTexCoord").outputs["UV"]
    else:
        n = nt.nodes.new("ShaderNodeUVMap")
        n.uv_map = uv_map
        src = n.outputs["UV"]
    m = nt.nodes.new("ShaderNodeMapping")
    m.vector_type = kind
    for name, value in (("Scale", scale), ("Location", location), ("Rotation", rotation)):
        if name in m.inputs:           # a Vector mapping has no Location socket
            m.inputs[name].default_value = value
    nt.links.new(src, m.inputs["Vector"])
    return m.outputs[0]


def absolute(nt, sock):
    """|x| of a float or vector output, as a colour (emission is never negative in our renderer)."""
    if sock.type == "VALUE":
        n = nt.nodes.new("ShaderNodeMath")
        n.operation = "ABSOLUTE"
    else:
        n = nt.nodes.new("ShaderNodeVectorMath")
        n.operation = "ABSOLUTE"
    nt.links.new(sock, n.inputs[0])
    return n.outputs[0]


# Non-linear colour spaces of 8-bit images (converted through Blender's OCIO config) and how much
# colour their test image may have: log spaces amplify a small step into a large one.
NONLINEAR_SPACES = {"Display P3": 0.3, "Rec.1886": 0.3, "Rec.2020": 0.2, "AgX Log": 0.03, "Filmic Log": 0.1,
                    "ACEScct": 0.05, "Khronos PBR Neutral sRGB": 0.3, "Rec.2100-PQ": 0.1}


# -- the cases: each returns the output socket that drives the tile's Emission Color -------------
def image_cases():
    c = {}
    for interp in ("Linear", "Closest", "Cubic", "Smart"):
        c[f"interpolation {interp}"] = lambda nt, i, interp=interp: tex(nt, i["srgb"], interp).outputs["Color"]
    for space in ("Non-Color", "Linear Rec.709", "ACEScg", "Linear Rec.2020", *NONLINEAR_SPACES):
        c[f"colour space {space}"] = lambda nt, i, space=space: tex(nt, i[space]).outputs["Color"]
    c["float image"] = lambda nt, i: tex(nt, i["float"]).outputs["Color"]
    c["alpha output, straight"] = lambda nt, i: tex(nt, i["srgb"]).outputs["Alpha"]
    for mode in ("PREMUL", "CHANNEL_PACKED", "NONE"):
        c[f"alpha mode {mode}, colour"] = lambda nt, i, mode=mode: tex(nt, i[mode]).outputs["Color"]
        c[f"alpha mode {mode}, alpha"] = lambda nt, i, mode=mode: tex(nt, i[mode]).outputs["Alpha"]

    def both_outputs(nt, i):
        """Alpha linked too: the colour output is unassociated (then multiplied back here)."""
        t = tex(nt, i["srgb"])
        m = nt.nodes.new("ShaderNodeMix")
        m.data_type, m.blend_type = "RGBA", "MULTIPLY"
        [x for x in m.inputs if x.identifier == "Factor_Float"][0].default_value = 1.0
        nt.links.new(t.outputs["Color"], [s for s in m.inputs if s.identifier == "A_Color"][0])
        nt.links.new(t.outputs["Alpha"], [s for s in m.inputs if s.identifier == "B_Color"][0])
        return [s for s in m.outputs if s.identifier == "Result_Color"][0]
    c["colour with the alpha output linked"] = both_outputs
    for ext in ("REPEAT", "EXTEND", "CLIP", "MIRROR"):
        for interp in ("Linear", "Closest", "Cubic"):
            c[f"extension {ext} {interp}"] = lambda nt, i, ext=ext, interp=interp: tex(
                nt, i["srgb"], interp, ext, mapping(nt)).outputs["Color"]
    for kind in ("POINT", "TEXTURE", "VECTOR"):
        c[f"mapping {kind}"] = lambda nt, i, kind=kind: tex(nt, i["srgb"], "Linear", "REPEAT",
                                                          mapping(nt, kind)).outputs["Color"]
    c["UV Map node, second map"] = lambda nt, i: tex(nt, i["srgb"], "Linear", "REPEAT",
                                                    mapping(nt, uv_map="Second", scale=(1, 1, 1), location=(0, 0, 0),
                                                            rotation=(0, 0, 0))).outputs["Color"]
    return c


def mix_cases():
    c = {}
    blends = ("MIX", "ADD", "MULTIPLY", "SCREEN", "OVERLAY", "SUBTRACT", "DIVIDE", "DIFFERENCE", "EXCLUSION",
              "DARKEN", "LIGHTEN", "DODGE", "BURN", "SOFT_LIGHT", "LINEAR_LIGHT", "HUE", "SATURATION", "VALUE",
              "COLOR")
    for blend in blends:
        def build(nt, i, blend=blend, clamp=blend in ("ADD", "LINEAR_LIGHT")):
            m = nt.nodes.new("ShaderNodeMix")
            m.data_type, m.blend_type, m.clamp_result = "RGBA", blend, clamp
            [x for x in m.inputs if x.identifier == "Factor_Float"][0].default_value = 0.7
            ins = {s.identifier: s for s in m.inputs}
            nt.links.new(tex(nt, i["srgb"]).outputs["Color"], ins["A_Color"])
            nt.links.new(tex(nt, i["second"], "Closest").outputs["Color"], ins["B_Color"])
            return absolute(nt, [s for s in m.outputs if s.identifier == "Result_Color"][0])
        c[f"mix {blend}"] = build

    def legacy(nt, i):
        m = nt.nodes.new("ShaderNodeMixRGB")
        m.blend_type = "OVERLAY"
        nt.links.new(tex(nt, i["srgb"]).outputs["Alpha"], m.inputs["Fac"])
        nt.links.new(tex(nt, i["srgb"]).outputs["Color"], m.inputs["Color1"])
        m.inputs["Color2"].default_value = (0.9, 0.2, 0.4, 1)
        return m.outputs[0]
    c["MixRGB (legacy), textured factor"] = legacy
    for dt in ("FLOAT", "VECTOR"):
        def mixdt(nt, i, dt=dt):
            m = nt.nodes.new("ShaderNodeMix")
            m.data_type = dt
            ins = {s.identifier: s for s in m.inputs}
            suffix = "Float" if dt == "FLOAT" else "Vector"
            nt.links.new(tex(nt, i["srgb"]).outputs["Alpha"], ins["Factor_Float"])
            nt.links.new(tex(nt, i["srgb"]).outputs["Color"], ins[f"A_{suffix}"])
            nt.links.new(tex(nt, i["second"]).outputs["Color"], ins[f"B_{suffix}"])
            return [s for s in m.outputs if s.identifier == f"Result_{suffix}"][0]
        c[f"mix {dt}"] = mixdt
    return c


MATH_OPS = ("ADD", "SUBTRACT", "MULTIPLY", "DIVIDE", "MULTIPLY_ADD", "POWER", "LOGARITHM", "SQRT", "INVERSE_SQRT",
            "ABSOLUTE", "EXPONENT", "MINIMUM", "MAXIMUM", "LESS_THAN", "GREATER_THAN", "SIGN", "COMPARE",
            "SMOOTH_MIN", "SMOOTH_MAX", "ROUND", "FLOOR", "CEIL", "TRUNC", "FRACT", "MODULO", "FLOORED_MODULO",
            "WRAP", "SNAP", "PINGPONG", "SINE", "COSINE", "TANGENT", "ARCSINE", "ARCCOSINE", "ARCTANGENT",
            "SINH", "COSH", "TANH", "ARCTAN2", "RADIANS", "DEGREES")
VECTOR_OPS = ("ADD", "SUBTRACT", "MULTIPLY", "DIVIDE", "MULTIPLY_ADD", "CROSS_PRODUCT", "PROJECT", "REFLECT",
              "DOT_PRODUCT", "DISTANCE", "LENGTH", "SCALE", "NORMALIZE", "ABSOLUTE", "MINIMUM", "MAXIMUM", "FLOOR",
              "CEIL", "FRACTION", "MODULO", "WRAP", "SNAP", "SINE", "COSINE", "TANGENT", "FACEFORWARD", "POWER",
              "SIGN")


def math_cases():
    c = {}

    def channel(nt, i, k, scale, offset):
        sep = nt.nodes.new("ShaderNodeSeparateColor")
        nt.links.new(tex(nt, i["srgb"]).outputs["Color"], sep.inputs[0])
        mul = nt.nodes.new("ShaderNodeMath")
        mul.operation = "MULTIPLY_ADD"
        nt.links.new(sep.outputs[k], mul.inputs[0])
        mul.inputs[1].default_value, mul.inputs[2].default_value = scale, offset
        return mul.outputs[0]
    # Inputs away from every operation's singularities (a in 0.1..1.1, b in 1.2..2.2): near one, the
    # pixels' jitter alone would separate two correct renders.  Step functions get a wider a, so that
    # their tiles hold several steps rather than a thin sliver of one.
    steps = {"FLOOR", "CEIL", "ROUND", "TRUNC", "COMPARE", "SNAP", "LESS_THAN", "GREATER_THAN", "MODULO",
             "FLOORED_MODULO", "WRAP", "PINGPONG", "FRACT"}
    for op in MATH_OPS:
        def build(nt, i, op=op):
            n = nt.nodes.new("ShaderNodeMath")
            n.operation = op
            n.use_clamp = op in ("EXPONENT",)
            nt.links.new(channel(nt, i, 0, 3.0 if op in steps else 1.0, 0.1), n.inputs[0])
            nt.links.new(channel(nt, i, 1, 1.0, 1.2), n.inputs[1])
            n.inputs[2].default_value = 0.3
            return absolute(nt, n.outputs[0])
        c[f"math {op}"] = build
    for op in VECTOR_OPS:
        def vbuild(nt, i, op=op):
            n = nt.nodes.new("ShaderNodeVectorMath")
            n.operation = op
            wide = op in ("SNAP", "MODULO", "WRAP", "FLOOR", "CEIL", "FRACTION")
            nt.links.new(mapping(nt, scale=(3.0, 2.4, 1.0) if wide else (1.0, 0.8, 1.0), location=(0.1, 0.1, 0.2),
                                 rotation=(0, 0, 0.2)), n.inputs[0])
            shifted = nt.nodes.new("ShaderNodeVectorMath")
            shifted.operation = "ADD"
            nt.links.new(tex(nt, i["srgb"]).outputs["Color"], shifted.inputs[0])
            shifted.inputs[1].default_value = (1.2, 1.2, 1.2)
            nt.links.new(shifted.outputs[0], n.inputs[1])
            n.inputs[2].default_value = (0.3, -0.2, 0.5)
            n.inputs[3].default_value = 0.7
            out = n.outputs["Value"] if op in ("DOT_PRODUCT", "DISTANCE", "LENGTH") else n.outputs["Vector"]
            return absolute(nt, out)
        c[f"vector math {op}"] = vbuild
    return c


def other_cases():
    c = {}

    def simple(kind, setup=None, out=0, color_input="Color"):
        def build(nt, i):
            n = nt.nodes.new(kind)
            if setup:
                setup(n)
            nt.links.new(tex(nt, i["srgb"]).outputs["Color"], n.inputs[color_input])
            return absolute(nt, n.outputs[out])
        return build
    c["invert"] = simple("ShaderNodeInvert", lambda n: n.inputs["Fac"].__setattr__("default_value", 0.8))
    c["gamma"] = simple("ShaderNodeGamma", lambda n: n.inputs["Gamma"].__setattr__("default_value", 2.2))
    c["bright / contrast"] = simple("ShaderNodeBrightContrast", lambda n: (
        n.inputs["Bright"].__setattr__("default_value", 0.1), n.inputs["Contrast"].__setattr__("default_value", 0.6)))
    c["hue / saturation / value"] = simple("ShaderNodeHueSaturation", lambda n: (
        n.inputs["Hue"].__setattr__("default_value", 0.3), n.inputs["Saturation"].__setattr__("default_value", 1.4),
        n.inputs["Value"].__setattr__("default_value", 0.8)))
    c["RGB to BW"] = simple("ShaderNodeRGBToBW", out=0)
    for mode in ("RGB", "HSV", "HSL"):
        def sep(nt, i, mode=mode):
            s = nt.nodes.new("ShaderNodeSeparateColor")
            s.mode = mode
            nt.links.new(tex(nt, i["srgb"]).outputs["Color"], s.inputs[0])
            comb = nt.nodes.new("ShaderNodeCombineColor")
            comb.mode = mode
            nt.links.new(s.outputs[0], comb.inputs[1])
            nt.links.new(s.outputs[1], comb.inputs[2])
            nt.links.new(s.outputs[2], comb.inputs[0])
            return comb.outputs[0]
        c[f"separate / combine colour {mode}"] = sep

    def xyz(nt, i):
        s = nt.nodes.new("ShaderNodeSeparateXYZ")
        nt.links.new(mapping(nt), s.inputs[0])
        comb = nt.nodes.new("ShaderNodeCombineXYZ")
        nt.links.new(s.outputs["Y"], comb.inputs["X"])
        nt.links.new(s.outputs["X"], comb.inputs["Z"])
        return absolute(nt, comb.outputs[0])
    c["separate / combine XYZ"] = xyz
    for interp in ("LINEAR", "CONSTANT", "EASE", "B_SPLINE", "CARDINAL"):
        def ramp(nt, i, interp=interp):
            r = nt.nodes.new("ShaderNodeValToRGB")
            r.color_ramp.interpolation = interp
            r.color_ramp.elements[0].color = (0.1, 0.2, 0.9, 1)
            r.color_ramp.elements.new(0.4).color = (0.9, 0.5, 0.1, 0.5)
            r.color_ramp.elements[-1].color = (0.2, 0.9, 0.3, 1)
            nt.links.new(tex(nt, i["srgb"]).outputs["Alpha"], r.inputs["Fac"])
            return r.outputs["Color"]
        c[f"colour ramp {interp}"] = ramp
    for kind in ("MINMAX", "RANGE"):
        def clamp(nt, i, kind=kind):
            n = nt.nodes.new("ShaderNodeClamp")
            n.clamp_type = kind
            nt.links.new(tex(nt, i["srgb"]).outputs["Alpha"], n.inputs["Value"])
            n.inputs["Min"].default_value, n.inputs["Max"].default_value = 0.7, 0.35
            return n.outputs[0]
        c[f"clamp {kind}"] = clamp
    for kind in ("LINEAR", "STEPPED", "SMOOTHSTEP", "SMOOTHERSTEP"):
        def map_range(nt, i, kind=kind):
            n = nt.nodes.new("ShaderNodeMapRange")
            n.interpolation_type = kind
            ins = {s.identifier: s for s in n.inputs}
            nt.links.new(tex(nt, i["srgb"]).outputs["Alpha"], ins["Value"])
            ins["From Min"].default_value, ins["From Max"].default_value = 0.3, 0.9
            ins["To Min"].default_value, ins["To Max"].default_value = 0.1, 0.8
            ins["Steps"].default_value = 3
            return n.outputs["Result"]
        c[f"map range {kind}"] = map_range

    def rgb_value(nt, i):
        rgb = nt.nodes.new("ShaderNodeRGB")
        rgb.outputs[0].default_value = (0.3, 0.6, 0.9, 1)
        val = nt.nodes.new("ShaderNodeValue")
        val.outputs[0].default_value = 0.5
        m = nt.nodes.new("ShaderNodeMixRGB")
        nt.links.new(val.outputs[0], m.inputs["Fac"])
        nt.links.new(rgb.outputs[0], m.inputs["Color1"])
        nt.links.new(tex(nt, i["srgb"]).outputs["Color"], m.inputs["Color2"])
        return m.outputs[0]
    c["RGB and Value nodes"] = rgb_value
    return c


def coordinate_cases():
    """Texture Coordinate and Geometry outputs, made visible as |sin(k x)| colours; the tiles'
    objects are turned and scaled (TRANSFORMS) so object space differs from world space."""
    def wave(nt, sock, k=7.0):
        s = nt.nodes.new("ShaderNodeVectorMath")
        s.operation, s.inputs["Scale"].default_value = "SCALE", k
        nt.links.new(sock, s.inputs[0])
        sin = nt.nodes.new("ShaderNodeVectorMath")
        sin.operation = "SINE"
        nt.links.new(s.outputs[0], sin.inputs[0])
        return absolute(nt, sin.outputs[0])

    def coord(output, k=7.0):
        return lambda nt, i: wave(nt, nt.nodes.new("ShaderNodeTexCoord").outputs[output], k)

    def other_object(nt, i):
        tc = nt.nodes.new("ShaderNodeTexCoord")
        tc.object = bpy.data.objects["reference empty"]
        return wave(nt, tc.outputs["Object"])

    def geometry(output, k=7.0):
        return lambda nt, i: wave(nt, nt.nodes.new("ShaderNodeNewGeometry").outputs[output], k)

    def generated_image(nt, i):
        return tex(nt, i["srgb"], "Linear", "REPEAT", nt.nodes.new("ShaderNodeTexCoord").outputs["Generated"]
                   ).outputs["Color"]
    return {"coordinates Generated": coord("Generated", 5.0), "coordinates Object": coord("Object"),
            "coordinates Object of another object": other_object, "coordinates Normal": coord("Normal", 2.0),
            "Generated into an image": generated_image, "Geometry Position": geometry("Position"),
            "Geometry Normal": geometry("Normal", 2.0)}


# Object transforms (rotation, scale) of some tiles, small enough that each stays inside its tile.
TRANSFORMS = {"coordinates Object": ((0.3, 0.0, 0.6), (0.7, 0.78, 1.0)),
              "coordinates Generated": ((0.0, 0.0, -0.4), (0.8, 0.6, 1.0)),
              "coordinates Normal": ((0.5, -0.3, 0.2), (0.8, 0.8, 1.0)),
              "Generated into an image": ((0.0, 0.0, 0.3), (0.85, 0.85, 1.0))}

def procedural_cases():
    """Checker (Generated coordinates by default, and through a Mapping node) and every Gradient type."""
    def checker(vector=False):
        def build(nt, i):
            n = nt.nodes.new("ShaderNodeTexChecker")
            n.inputs["Color1"].default_value = (0.9, 0.5, 0.1, 1)
            n.inputs["Color2"].default_value = (0.1, 0.3, 0.7, 1)
            n.inputs["Scale"].default_value = 3.0
            if vector:
                nt.links.new(mapping(nt), n.inputs["Vector"])
            return n.outputs["Color"]
        return build

    def gradient(kind):
        def build(nt, i):
            n = nt.nodes.new("ShaderNodeTexGradient")
            n.gradient_type = kind
            src = nt.nodes.new("ShaderNodeTexCoord").outputs["Object"]
            nt.links.new(src, n.inputs["Vector"])
            return n.outputs["Color"] if kind != "RADIAL" else n.outputs["Fac"]
        return build
    def noise(dims, detail=2.0, distortion=0.0, normalize=True, output="Color", scale=4.0, kind="FBM"):
        def build(nt, i):
            n = nt.nodes.new("ShaderNodeTexNoise")
            n.noise_dimensions, n.normalize, n.noise_type = dims, normalize, kind
            for name, value in (("Offset", 0.7), ("Gain", 1.3)):
                if kind != "FBM" and name in n.inputs:      # the sockets this type shows
                    n.inputs[name].default_value = value
            n.inputs["Scale"].default_value, n.inputs["Detail"].default_value = scale, detail
            n.inputs["Distortion"].default_value = distortion
            if "W" in n.inputs:
                n.inputs["W"].default_value = 0.37
            if "Vector" in n.inputs:          # 1D noise reads W only
                nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["Object"], n.inputs["Vector"])
            else:
                sep = nt.nodes.new("ShaderNodeSeparateXYZ")
                nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["Object"], sep.inputs[0])
                nt.links.new(sep.outputs["X"], n.inputs["W"])
            signed = not normalize or kind != "FBM"
            out = absolute(nt, n.outputs[output]) if signed else n.outputs[output]
            if kind != "FBM":       # the fractal types reach far beyond 1: scale them into view
                m = nt.nodes.new("ShaderNodeVectorMath")
                m.operation, m.inputs["Scale"].default_value = "SCALE", 0.25
                nt.links.new(out, m.inputs[0])
                out = m.outputs[0]
            return out
        return build
    c = {"checker Generated": checker(), "checker through Mapping": checker(True),
         "noise 3D": noise("3D"), "noise 3D Fac, 5.5 octaves, distorted": noise("3D", 5.5, 0.8, output="Fac"),
         "noise 2D not normalized": noise("2D", 3.0, normalize=False), "noise 4D": noise("4D", 1.5),
         "noise 1D": noise("1D", 2.0, 0.4)}
    for kind in ("MULTIFRACTAL", "HETERO_TERRAIN", "HYBRID_MULTIFRACTAL", "RIDGED_MULTIFRACTAL"):
        c[f"noise 3D {kind}"] = noise("3D", 3.5, kind=kind)

    def wave(kind, direction, profile, distortion=0.0):
        def build(nt, i):
            n = nt.nodes.new("ShaderNodeTexWave")
            n.wave_type, n.wave_profile = kind, profile
            if kind == "BANDS":
                n.bands_direction = direction
            else:
                n.rings_direction = direction
            n.inputs["Scale"].default_value, n.inputs["Distortion"].default_value = 1.5, distortion
            n.inputs["Phase Offset"].default_value = 0.4
            nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["Object"], n.inputs["Vector"])
            return n.outputs["Color"]
        return build
    for args in (("BANDS", "X", "SIN"), ("BANDS", "DIAGONAL", "SAW", 3.0), ("RINGS", "SPHERICAL", "TRI"),
                 ("RINGS", "Z", "SIN", 2.0)):
        c["wave " + " ".join(str(a) for a in args)] = wave(*args)

    def voronoi(dims, feature, metric, output, detail=0.0, normalize=False):
        def build(nt, i):
            n = nt.nodes.new("ShaderNodeTexVoronoi")
            n.voronoi_dimensions, n.feature, n.distance, n.normalize = dims, feature, metric, normalize
            n.inputs["Scale"].default_value, n.inputs["Randomness"].default_value = 3.0, 0.8
            if "Detail" in n.inputs:
                n.inputs["Detail"].default_value = detail
            if "Exponent" in n.inputs:
                n.inputs["Exponent"].default_value = 1.5
            nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["Object"], n.inputs["Vector"])
            return absolute(nt, n.outputs[output]) if output == "Position" else n.outputs[output]
        return build
    for args in (("3D", "F1", "EUCLIDEAN", "Color"), ("3D", "F1", "EUCLIDEAN", "Distance"),
                 ("3D", "F2", "MANHATTAN", "Distance", 2.5, True), ("3D", "SMOOTH_F1", "EUCLIDEAN", "Color"),
                 ("3D", "F1", "CHEBYCHEV", "Position"), ("2D", "F1", "MINKOWSKI", "Distance"),
                 ("2D", "F2", "EUCLIDEAN", "Color", 1.0), ("2D", "SMOOTH_F1", "EUCLIDEAN", "Distance"),
                 ("3D", "DISTANCE_TO_EDGE", "EUCLIDEAN", "Distance"),
                 ("2D", "DISTANCE_TO_EDGE", "EUCLIDEAN", "Distance", 2.0, True),
                 ("3D", "N_SPHERE_RADIUS", "EUCLIDEAN", "Radius"), ("2D", "N_SPHERE_RADIUS", "EUCLIDEAN", "Radius")):
        c["voronoi " + " ".join(str(a) for a in args)] = voronoi(*args)

    def node_on_object(kind, setup, output, scale_out=None):
        def build(nt, i):
            n = nt.nodes.new(kind)
            setup(n)
            src = nt.nodes.new("ShaderNodeTexCoord").outputs["Object"]
            if "Vector" in n.inputs:
                nt.links.new(src, n.inputs["Vector"])
            return n.outputs[output]
        return build

    def white(dims):
        def setup(n):
            n.noise_dimensions = dims
            if "W" in n.inputs:
                n.inputs["W"].default_value = 0.3
        return setup
    for dims in ("1D", "2D", "3D", "4D"):
        c[f"white noise {dims}"] = node_on_object("ShaderNodeTexWhiteNoise", white(dims), "Color")

    def magic_setup(depth):
        def setup(n):
            n.turbulence_depth = depth
            n.inputs["Scale"].default_value, n.inputs["Distortion"].default_value = 2.0, 1.7
        return setup
    c["magic depth 2"] = node_on_object("ShaderNodeTexMagic", magic_setup(2), "Color")
    c["magic depth 7 Fac"] = node_on_object("ShaderNodeTexMagic", magic_setup(7), "Fac")

    def brick_setup(n):
        n.offset, n.offset_frequency, n.squash, n.squash_frequency = 0.4, 2, 0.8, 3
        n.inputs["Scale"].default_value, n.inputs["Bias"].default_value = 3.0, 0.1
        n.inputs["Mortar Size"].default_value = 0.06      # mortar wider than a pixel: Fac is not all edges
        n.inputs["Color1"].default_value, n.inputs["Color2"].default_value = (0.8, 0.3, 0.1, 1), (0.3, 0.1, 0.05, 1)
        n.inputs["Mortar"].default_value = (0.7, 0.7, 0.65, 1)
    c["brick"] = node_on_object("ShaderNodeTexBrick", brick_setup, "Color")
    c["brick Fac"] = node_on_object("ShaderNodeTexBrick", brick_setup, "Fac")
    for kind in ("LINEAR", "QUADRATIC", "EASING", "DIAGONAL", "SPHERICAL", "QUADRATIC_SPHERE", "RADIAL"):
        c[f"gradient {kind}"] = gradient(kind)
    return c


CASES = {**image_cases(), **mix_cases(), **math_cases(), **other_cases(), **coordinate_cases(), **procedural_cases()}


def build_grid(cases):
    """One plane per case in a grid, each with its own emission-only material; an orthographic
    camera sees them all.  Returns the scene and each case's tile (row, column)."""
    bh.ensure_addon()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    rows = math.ceil(len(cases) / COLUMNS)
    sc.render.resolution_x, sc.render.resolution_y = COLUMNS * TILE, rows * TILE
    sc.render.resolution_percentage = 100
    sc.world = None
    images = {"srgb": new_image("srgb"), "second": new_image("second", 5, 7, seed=3), "float": new_image("float", float_buffer=True)}
    for space in ("Non-Color", "Linear Rec.709", "ACEScg", "Linear Rec.2020"):
        # Muted colours: a wide-gamut colour converted to Rec.709 can go negative, and our emission is
        # never negative where Cycles' may be.
        images[space] = new_image(space, colorspace=space, seed=1, muted=0.3)
    for space in NONLINEAR_SPACES:
        images[space] = new_image(space, colorspace=space, seed=1, muted=NONLINEAR_SPACES[space])
    for mode in ("PREMUL", "CHANNEL_PACKED", "NONE"):
        images[mode] = new_image(mode, alpha_mode=mode, seed=2)
    where = {}
    ref = bpy.data.objects.new("reference empty", None)
    ref.location, ref.rotation_euler, ref.scale = (0.3, -0.2, 0.1), (0.2, 0.1, 0.7), (0.5, 0.8, 1.0)
    sc.collection.objects.link(ref)
    for k, (name, build) in enumerate(cases.items()):
        r, col = divmod(k, COLUMNS)
        me = bpy.data.meshes.new(name)
        # A plane slightly smaller than its tile, so no pixel straddles two tiles.
        h = 0.45
        me.from_pydata([(-h, -h, 0), (h, -h, 0), (h, h, 0), (-h, h, 0)], [], [(0, 1, 2, 3)])
        for layer_name, uvs in (("UVMap", [(0, 0), (1, 0), (1, 1), (0, 1)]), ("Second", [(0.2, 0.1), (0.9, 0.3), (0.7, 1.1), (-0.1, 0.8)])):
            layer = me.uv_layers.new(name=layer_name)
            for loop, co in zip(me.loops, uvs):
                layer.data[loop.index].uv = co
        me.uv_layers["UVMap"].active_render = True
        ob = bpy.data.objects.new(name, me)
        ob.location = (col - (COLUMNS - 1) / 2, (rows - 1) / 2 - r, 0)
        if name in TRANSFORMS:
            ob.rotation_euler, ob.scale = TRANSFORMS[name]
        sc.collection.objects.link(ob)
        m = bpy.data.materials.new(name)
        nt = m.node_tree
        nt.nodes.clear()
        out = nt.nodes.new("ShaderNodeOutputMaterial")
        em = nt.nodes.new("ShaderNodeEmission")
        nt.links.new(em.outputs[0], out.inputs["Surface"])
        nt.links.new(build(nt, images), em.inputs["Color"])
        me.materials.append(m)
        where[name] = (r, col)
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    cam.data.type, cam.data.ortho_scale, cam.data.sensor_fit = "ORTHO", float(COLUMNS), "HORIZONTAL"
    cam.location = (0, 0, 5)
    sc.collection.objects.link(cam)
    sc.camera = cam
    return sc, where


def render_ours_and_cycles(sc, spp, bounces):
    sc.render.engine = "RESTIR_GI"
    sc.restir_gi.integrator, sc.restir_gi.samples, sc.restir_gi.max_bounces = "PT", spp, bounces
    ours = bh.render_still(sc)["Combined"][..., :3].astype(np.float64)
    bh.configure_cycles(sc, spp, bounces, seed=3)
    cycles = bh.render_still(sc)["Combined"][..., :3].astype(np.float64)
    return ours, cycles


def render_tiles(cases):
    """Each case's tile in our render and in Cycles' ({case: (ours, cycles)}) and the export's warnings."""
    sc, where = build_grid(cases)
    from addon.export import export_scene
    warnings = export_scene(bpy.context.evaluated_depsgraph_get()).warnings
    ours, cycles = render_ours_and_cycles(sc, SPP, 0)
    tiles = {case: tuple(img[r * TILE:(r + 1) * TILE, c * TILE:(c + 1) * TILE] for img in (ours, cycles))
             for case, (r, c) in where.items()}
    return tiles, warnings


GRID_PARTS = 2     # the grid renders in this many parts, so two xdist workers can share the work


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    """The grid's renders (about two minutes in all), made once per test session: xdist workers
    share them through files in the session's temporary folder.  A worker renders every part no
    other worker is rendering (each part has a lock), then waits for the rest."""
    base = tmp_path_factory.getbasetemp()
    shared = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base   # the parent: this session's
    names = list(CASES)
    parts = [names[k::GRID_PARTS] for k in range(GRID_PARTS)]

    def files(k):
        return shared / f"texture_grid_{k}.npz", shared / f"texture_grid_{k}.json"

    def render_part(k):
        images, meta = files(k)
        if meta.exists():
            return
        tiles, warnings = render_tiles({n: CASES[n] for n in parts[k]})
        np.savez(images, **{f"{i}_{j}": tiles[n][j] for i, n in enumerate(parts[k]) for j in (0, 1)})
        meta.write_text(json.dumps(warnings))      # written last: marks the part complete

    locks = [open(shared / f"texture_grid_{k}.lock", "w") for k in range(GRID_PARTS)]
    try:
        for k, lock in enumerate(locks):           # the parts nobody is rendering
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                continue
            render_part(k)
            fcntl.flock(lock, fcntl.LOCK_UN)
        for k, lock in enumerate(locks):           # then the others, once their renderer is done
            fcntl.flock(lock, fcntl.LOCK_EX)
            render_part(k)                         # (a worker that died half-way left no json)
            fcntl.flock(lock, fcntl.LOCK_UN)
    finally:
        for lock in locks:
            lock.close()
    tiles, warnings = {}, []
    for k in range(GRID_PARTS):
        images, meta = files(k)
        warnings += json.loads(meta.read_text())
        with np.load(images) as z:
            tiles.update({n: (z[f"{i}_0"], z[f"{i}_1"]) for i, n in enumerate(parts[k])})
    return tiles, warnings


def test_no_node_of_the_grid_is_unsupported(grid):
    assert grid[1] == []


def grid_error(a, b):
    """The comparison of one tile: relMSE (MSE for a black tile) of 3x3-pixel block means, and the
    relative difference of the means.  Blocks: where a node steps (floor, compare, snap, closest
    texels) the pixels along the step are noisy in both renders (how many of their samples fall on
    each side)."""
    a3, b3 = (x.reshape(TILE // 3, 3, TILE // 3, 3, 3).mean(axis=(1, 3)) for x in (a, b))
    err = rel_mse(a3, b3) if b.mean() > 1e-4 else float(np.mean((a3 - b3) ** 2))
    return err, abs(a.mean() - b.mean()) <= max(0.01 * b.mean(), 2e-3)


@pytest.mark.parametrize("case", list(CASES))
def test_node_matches_cycles(grid, case):
    a, b = grid[0][case]
    err, means_agree = grid_error(a, b)
    assert err < 2e-3, (case, err, a.mean(), b.mean())
    assert means_agree, (case, a.mean(), b.mean())


def test_the_grid_check_sees_a_wrong_node(grid, monkeypatch):
    """Negative control: the same comparison on a tile whose node is computed wrongly (gamma 2.4
    instead of 2.2) fails."""
    from restir_gi_core import nodes
    gamma = nodes.OPS["gamma"]
    monkeypatch.setitem(nodes.OPS, "gamma", lambda args, p: gamma([args[0], args[1] * 1.09], p))
    sc, where = build_grid({"gamma": CASES["gamma"]})
    sc.render.engine = "RESTIR_GI"
    sc.restir_gi.integrator, sc.restir_gi.samples, sc.restir_gi.max_bounces = "PT", SPP, 0
    ours = bh.render_still(sc)["Combined"][..., :3].astype(np.float64)
    err, means_agree = grid_error(ours[:TILE, :TILE], grid[0]["gamma"][1])
    assert err > 2e-3 or not means_agree


# -- textured BSDFs, lit -----------------------------------------------------------------------------
def lit_scene():
    """A floor whose Diffuse colour is an image through a Mapping node, a wall mixing two Diffuse
    BSDFs by a Non-Color texture, a sun and an area light, a dim world, a perspective camera."""
    bh.ensure_addon()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 48, 32, 100
    images = {"srgb": new_image("srgb"), "data": new_image("data", 6, 6, colorspace="Non-Color", seed=5)}

    def plane(name, verts, build):
        me = bpy.data.meshes.new(name)
        me.from_pydata(verts, [], [(0, 1, 2, 3)])
        layer = me.uv_layers.new(name="UVMap")
        for loop, co in zip(me.loops, [(0, 0), (1, 0), (1, 1), (0, 1)]):
            layer.data[loop.index].uv = co
        m = bpy.data.materials.new(name)
        nt = m.node_tree
        nt.nodes.clear()
        out = nt.nodes.new("ShaderNodeOutputMaterial")
        nt.links.new(build(nt), out.inputs["Surface"])
        me.materials.append(m)
        ob = bpy.data.objects.new(name, me)
        sc.collection.objects.link(ob)
        return ob

    def floor(nt):
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        nt.links.new(tex(nt, images["srgb"], "Linear", "REPEAT", mapping(nt, scale=(3, 3, 1), rotation=(0, 0, 0.3))
                         ).outputs["Color"], d.inputs["Color"])
        return d.outputs[0]

    def wall(nt):
        a, b = nt.nodes.new("ShaderNodeBsdfDiffuse"), nt.nodes.new("ShaderNodeBsdfDiffuse")
        a.inputs["Color"].default_value, b.inputs["Color"].default_value = (0.8, 0.2, 0.1, 1), (0.1, 0.3, 0.8, 1)
        mix = nt.nodes.new("ShaderNodeMixShader")
        sep = nt.nodes.new("ShaderNodeSeparateColor")
        nt.links.new(tex(nt, images["data"], "Closest").outputs["Color"], sep.inputs[0])
        nt.links.new(sep.outputs["Green"], mix.inputs["Fac"])
        nt.links.new(a.outputs[0], mix.inputs[1])
        nt.links.new(b.outputs[0], mix.inputs[2])
        return mix.outputs[0]
    plane("floor", [(-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0)], floor)
    plane("wall", [(-2, 1, 0), (2, 1, 0), (2, 1, 2), (-2, 1, 2)], wall)
    light_rig(sc, (0.6, 0.2, 0.4), ((0.8, -0.5, 1.6), (0.3, -0.4, 0)), ((0.3, -3.2, 1.3), (math.radians(78), 0, math.radians(5))))
    return sc


def light_rig(sc, sun_rotation, area_pose, camera_pose):
    """A sun (3 W/m^2), a 0.6 m area light (30 W), a dim blue-grey world and a perspective camera;
    poses are (location, rotation)."""
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.data.energy, sun.rotation_euler = 3.0, sun_rotation
    area = bpy.data.objects.new("area", bpy.data.lights.new("area", "AREA"))
    area.data.energy, area.data.size = 30.0, 0.6
    area.location, area.rotation_euler = area_pose
    for ob in (sun, area):
        sc.collection.objects.link(ob)
    world = bpy.data.worlds.new("world")
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.05, 0.06, 0.08, 1)
    sc.world = world
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    cam.location, cam.rotation_euler = camera_pose
    sc.collection.objects.link(cam)
    sc.camera = cam


def test_textured_bsdfs_lit_by_lights_match_cycles():
    sc = lit_scene()
    ours, cycles = render_ours_and_cycles(sc, 256, 3)
    rel = rel_mse(ours, cycles)
    means = ours.mean(axis=(0, 1)) / cycles.mean(axis=(0, 1))
    assert rel < 0.01 and np.all(np.abs(means - 1) < 0.015), (rel, means)


def test_restir_gi_with_textured_bsdfs_converges_to_the_path_tracer():
    """Frame-averaged ReSTIR GI on the textured scene (history carried over 6 frames, 4 chains) has
    the path tracer's image mean."""
    from addon.export import export_scene
    from restir_gi_core import RenderSettings, render_frame
    sc = lit_scene()
    cs = export_scene(bpy.context.evaluated_depsgraph_get())
    assert "textures" in render_frame(cs, RenderSettings(8, 8, samples=1, max_bounces=3)).stats["effects"]
    ref = render_frame(cs, RenderSettings(48, 32, samples=512, max_bounces=3, seed=9)).passes["Combined"][..., :3]
    s = RenderSettings(48, 32, samples=4, max_bounces=3, integrator="restir", seed=21)
    hist, means = None, []
    for f in range(1, 7):
        cs.frame = f
        r = render_frame(cs, s, history=hist)
        hist = r.history
        means.append(r.passes["Combined"][..., :3].mean())
    assert r.stats["reused_temporal"] > 0
    assert abs(np.mean(means) / ref.mean() - 1) < 0.02, (np.mean(means), ref.mean())


# -- image files: UDIM tiles, sequences, 8- and 16-bit files ---------------------------------------
def write_png(path, w, h, seed, sixteen=False, gain=1.0):
    """A PNG with the test pattern (colour times `gain`), written by Blender (16-bit: through a float image)."""
    img = bpy.data.images.new(os.path.basename(path), w, h, alpha=True, float_buffer=sixteen)
    px = pattern(w, h, seed)
    px[..., :3] *= gain
    img.pixels.foreach_set(px.ravel())
    if sixteen:
        sc = bpy.context.scene
        sc.render.image_settings.file_format, sc.render.image_settings.color_depth = "PNG", "16"
        sc.render.image_settings.color_mode = "RGBA"
        img.save_render(path, scene=sc)
    else:
        img.filepath_raw, img.file_format = path, "PNG"
        img.save()
    bpy.data.images.remove(img)


def write_movie(path, frames):
    """A lossless movie (FFV1 in Matroska) of PNG files, rendered by Blender's sequencer."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    first = bpy.data.images.load(frames[0])
    sc.render.resolution_x, sc.render.resolution_y = first.size
    sc.render.resolution_percentage = 100
    sc.view_settings.view_transform = "Standard"
    sc.sequence_editor_create()
    strip = sc.sequence_editor.strips.new_image("frames", frames[0], 1, 1)
    for f in frames[1:]:
        strip.elements.append(os.path.basename(f))
    sc.frame_start, sc.frame_end = 1, len(frames)
    settings = sc.render.image_settings
    settings.media_type, settings.file_format = "VIDEO", "FFMPEG"
    sc.render.ffmpeg.format, sc.render.ffmpeg.codec = "MKV", "FFV1"
    sc.render.filepath = path
    bpy.ops.render.render(animation=True)
    out = [f for f in os.listdir(os.path.dirname(path)) if f.startswith(os.path.basename(path))]
    assert len(out) == 1, out
    return os.path.join(os.path.dirname(path), out[0])


def file_cases(folder):
    def on_disk(nt, i, name="disk8.png"):
        return tex(nt, bpy.data.images.load(os.path.join(folder, name))).outputs["Color"]

    def udim(nt, i, location=(0, 0, 0)):
        img = bpy.data.images.load(os.path.join(folder, "tiles.1001.png"), check_existing=False)
        img.source = "TILED"
        return tex(nt, img, "Linear", "REPEAT", mapping(nt, scale=(2, 1, 1), location=location,
                                                        rotation=(0, 0, 0))).outputs["Color"]

    def missing_file(nt, i):
        img = bpy.data.images.new("gone", 4, 4)
        img.source, img.filepath = "FILE", os.path.join(folder, "not_there.png")
        return tex(nt, img).outputs["Color"]

    def sequence(nt, i):
        img = bpy.data.images.load(os.path.join(folder, "seq_0001.png"))
        img.source = "SEQUENCE"
        t = tex(nt, img)
        t.image_user.frame_duration, t.image_user.frame_start, t.image_user.frame_offset = 3, 1, 0
        t.image_user.use_auto_refresh = True
        return t.outputs["Color"]
    def movie(nt, i):
        img = bpy.data.images.load(os.path.join(folder, "movie.mkv"))
        assert img.source == "MOVIE"
        t = tex(nt, img)
        t.image_user.frame_duration, t.image_user.frame_start, t.image_user.frame_offset = 3, 1, 0
        t.image_user.use_auto_refresh = True
        return t.outputs["Color"]

    def linear16(nt, i):
        img = bpy.data.images.load(os.path.join(folder, "disk16.png"), check_existing=False)
        img.colorspace_settings.name = "Linear Rec.709"
        return tex(nt, img).outputs["Color"]
    return {"8-bit PNG file": on_disk, "16-bit PNG file": lambda nt, i: on_disk(nt, i, "disk16.png"),
            "16-bit PNG file, Linear Rec.709": linear16, "UDIM tiles": udim,
            # Cycles truncates u toward zero to pick a tile and shows magenta where none is loaded.
            "UDIM tiles, u in (-1, 1)": lambda nt, i: udim(nt, i, (-1, 0, 0)),
            "UDIM tiles, v above the tiles": lambda nt, i: udim(nt, i, (0, 1, 0)),
            "missing file": missing_file,
            "image node without an image": lambda nt, i: nt.nodes.new("ShaderNodeTexImage").outputs["Color"],
            "image sequence, frame 2": sequence, "movie, frame 2": movie,
            "frame 1's file as a still": lambda nt, i: on_disk(nt, i, "seq_0001.png")}


def test_image_files_match_cycles(tmp_path):
    bh.ensure_addon()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    folder = str(tmp_path)
    write_png(os.path.join(folder, "disk8.png"), 8, 6, 11)
    write_png(os.path.join(folder, "disk16.png"), 8, 6, 12, sixteen=True)
    for n, seed in ((1001, 13), (1002, 14)):
        write_png(os.path.join(folder, f"tiles.{n}.png"), 6, 6, seed)
    for f in (1, 2, 3):
        # 16 x 16 for the movie made of them; each frame brighter than the one before
        write_png(os.path.join(folder, f"seq_{f:04d}.png"), 16, 16, 20 + f, gain=0.4 + 0.3 * f)
    os.replace(write_movie(os.path.join(folder, "movie_"), [os.path.join(folder, f"seq_{f:04d}.png") for f in (1, 2, 3)]),
               os.path.join(folder, "movie.mkv"))
    cases = file_cases(folder)
    sc, where = build_grid(cases)
    sc.frame_set(2)
    ours, cycles = render_ours_and_cycles(sc, SPP, 0)
    for case, (r, c) in where.items():
        a, b = (img[r * TILE:(r + 1) * TILE, c * TILE:(c + 1) * TILE] for img in (ours, cycles))
        a3, b3 = (x.reshape(TILE // 3, 3, TILE // 3, 3, 3).mean(axis=(1, 3)) for x in (a, b))
        assert rel_mse(a3, b3) < 2e-3 and abs(a.mean() - b.mean()) <= 0.01 * b.mean(), (case, a.mean(), b.mean())
    # The sequence shows frame 2's file, not the first one.
    seq, still = (ours[r * TILE:(r + 1) * TILE, c * TILE:(c + 1) * TILE]
                  for r, c in (where["image sequence, frame 2"], where["frame 1's file as a still"]))
    assert rel_mse(seq, still) > 5 * 2e-3, rel_mse(seq, still)    # 5x the agreement tolerance above
    # So does the movie made of those files.
    r, c = where["movie, frame 2"]
    film = ours[r * TILE:(r + 1) * TILE, c * TILE:(c + 1) * TILE]
    assert rel_mse(film, still) > 5 * 2e-3 and rel_mse(film, seq) < 2e-3, (rel_mse(film, still), rel_mse(film, seq))
