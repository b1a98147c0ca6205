"""Shader node trees -> the core's node expressions (restir_gi_core/nodes.py).

A linked input of a BSDF is followed upstream, node by node, into an expression the core evaluates
per shading point; an unlinked input is its socket's value.  Sockets convert as Cycles converts
them (a vector into a float input is the mean of its components, a colour is its luminance).  A
node the core does not evaluate gives one warning naming it, and its output is replaced by the
value its input socket would have unlinked.
"""
from __future__ import annotations

from ._core import core
from .images import Images

N = core.nodes

MATH_OPS = set(N.MATH)
INTERPOLATIONS = {"Closest", "Linear", "Cubic", "Smart"}


def _value(sock):
    v = sock.default_value
    try:
        return tuple(v)[:3]
    except TypeError:
        return float(v)


def _by_identifier(sockets, identifier):
    for s in sockets:
        if s.identifier == identifier:
            return s
    return None


class NodeReader:
    """Translates the node outputs one material (or world) reads, with one cache per tree."""

    def __init__(self, images: Images, problems: list, tree=None):
        self.images = images
        self.problems = problems
        self._memo: dict = {}
        # Cycles merges identical nodes of a shader graph (ShaderGraph::deduplicate_nodes): image
        # nodes reading the same image through the same vector all unassociate their colour once any
        # of them has its Alpha output linked.
        self._alpha_linked = {self._image_key(n) for n in (tree.nodes if tree is not None else ())
                              if n.bl_idname == "ShaderNodeTexImage" and n.outputs["Alpha"].is_linked}

    def _image_key(self, node):
        link = self._link(node.inputs["Vector"])
        vector = None if link is None else (link.from_node.as_pointer(), link.from_socket.identifier)
        image = node.image.as_pointer() if node.image is not None else 0
        return image, node.interpolation, node.extension, node.projection, vector

    # -- sockets -----------------------------------------------------------------------------------
    def input(self, node, name_or_socket, default=None, identifier: bool = False):
        """A node input as a python value (unlinked) or an Expr (linked)."""
        sock = name_or_socket if not isinstance(name_or_socket, str) else (
            _by_identifier(node.inputs, name_or_socket) if identifier else node.inputs.get(name_or_socket))
        if sock is None:
            return default
        link = self._link(sock)
        if link is None:
            return _value(sock) if hasattr(sock, "default_value") else default
        expr = self.output(link.from_node, link.from_socket)
        if expr is None:
            return _value(sock) if hasattr(sock, "default_value") else default
        # Cycles' implicit conversions between socket types.
        if sock.type == "VALUE" and expr.kind == "v":
            expr = N.node("average" if link.from_socket.type == "VECTOR" else "rgb_to_bw", expr, kind="f")
        elif sock.type in ("RGBA", "VECTOR") and expr.kind == "f":
            expr = N.node("combine_xyz", expr, expr, expr)
        return expr

    def expr(self, node, name, default, identifier: bool = False):
        """A node input as an Expr (constants wrapped)."""
        v = self.input(node, name, default, identifier)
        return v if isinstance(v, N.Expr) else N.const(v)

    @staticmethod
    def _link(sock):
        if not sock.is_linked:
            return None
        link = sock.links[0]
        if not link.is_valid or link.is_muted:
            return None
        while link.from_node.bl_idname == "NodeReroute":
            inner = link.from_node.inputs[0]
            if not inner.is_linked or not inner.links[0].is_valid or inner.links[0].is_muted:
                return None
            link = inner.links[0]
        return link

    # -- node outputs --------------------------------------------------------------------------------
    def output(self, node, socket):
        key = (node.as_pointer(), socket.identifier)
        if key not in self._memo:
            self._memo[key] = self._translate(node, socket)
        return self._memo[key]

    def texture_vector(self, node):
        """A procedural texture's Vector input; unlinked, Cycles' default: the Generated coordinates."""
        vector = self.input(node, "Vector", None)
        return vector if isinstance(vector, N.Expr) else N.Attribute("generated")

    def _unsupported(self, node, what="its output is unlinked"):
        self.problems.append(f"node '{node.name}' ({node.bl_idname}) is not supported: {what}")
        return None

    def _translate(self, node, socket):
        t = node.bl_idname
        out = socket.identifier
        e, c = self.expr, N.const
        if t == "ShaderNodeTexImage":
            img = node.image
            if img is None:         # Cycles shows its missing-texture magenta
                return c((1.0, 0.0, 1.0)) if out == "Color" else c(1.0)
            if node.projection != "FLAT":
                self.problems.append(f"node '{node.name}': {node.projection} projection is not supported (flat used)")
            vector = self.input(node, "Vector", None)
            vector = vector if isinstance(vector, N.Expr) else N.Attribute("uv:")
            interp = node.interpolation if node.interpolation in INTERPOLATIONS else "Linear"
            unassociate = node.outputs["Alpha"].is_linked or self._image_key(node) in self._alpha_linked
            return N.ImageTexture(self.images.index(img, node.image_user), vector, interp, node.extension,
                                  "alpha" if out == "Alpha" else "color", unassociate)
        if t in ("ShaderNodeTexChecker", "ShaderNodeTexGradient"):
            # Cycles: an unlinked texture Vector is the Generated coordinates.
            vector = self.texture_vector(node)
            output = "fac" if out == "Fac" else "color"
            kind = "f" if output == "fac" else "v"
            if t == "ShaderNodeTexChecker":
                return N.node("checker", vector, e(node, "Color1", (0.8, 0.8, 0.8)), e(node, "Color2", (0.2, 0.2, 0.2)),
                              e(node, "Scale", 5.0), params=(("output", output),), kind=kind)
            return N.node("gradient", vector, params=(("type", node.gradient_type), ("output", output)), kind=kind)
        if t == "ShaderNodeTexVoronoi":
            dims, feature, metric = int(node.voronoi_dimensions[0]), node.feature, node.distance
            wanted = {"DISTANCE_TO_EDGE": ("Distance",), "N_SPHERE_RADIUS": ("Radius",)}.get(
                feature, ("Distance", "Color", "Position"))
            if dims not in (2, 3) or out not in wanted:
                return self._unsupported(node, f"{node.voronoi_dimensions} and its {out} output are not supported "
                                               "yet (2D and 3D are; its input's value is used)")
            vector = self.texture_vector(node)
            args = [e(node, name, default) for name, default in (
                ("Scale", 5.0), ("Detail", 0.0), ("Roughness", 0.5), ("Lacunarity", 2.0), ("Smoothness", 1.0),
                ("Exponent", 0.5), ("Randomness", 1.0))]
            if any(isinstance(a, N.Expr) and not isinstance(a, N.Const) for a in args[1:]):
                return self._unsupported(node, "its inputs other than Vector and Scale must not be linked "
                                               "(the socket values are used)")
            output = "distance" if out == "Radius" else out.lower()
            return N.node("voronoi", vector, *args, params=(("dimensions", dims), ("feature", feature),
                                                            ("metric", metric),
                                                            ("normalize", bool(getattr(node, "normalize", False))),
                                                            ("output", output)),
                          kind="f" if output == "distance" else "v")
        if t == "ShaderNodeTexWhiteNoise":
            vector = self.input(node, "Vector", None)    # Cycles: unlinked, (0, 0, 0)
            vector = vector if isinstance(vector, N.Expr) else N.const((0.0, 0.0, 0.0))
            output = "value" if out == "Value" else "color"
            return N.node("white_noise", vector, e(node, "W", 0.0),
                          params=(("dimensions", int(node.noise_dimensions[0])), ("output", output)),
                          kind="f" if output == "value" else "v")
        if t in ("ShaderNodeTexMagic", "ShaderNodeTexBrick"):
            vector = self.texture_vector(node)
            output = "fac" if out == "Fac" else "color"
            kind = "f" if output == "fac" else "v"
            if t == "ShaderNodeTexMagic":
                return N.node("magic", vector, e(node, "Scale", 5.0), e(node, "Distortion", 1.0),
                              params=(("depth", int(node.turbulence_depth)), ("output", output)), kind=kind)
            return N.node("brick", vector, e(node, "Color1", (0.8, 0.8, 0.8)), e(node, "Color2", (0.2, 0.2, 0.2)),
                          e(node, "Mortar", (0.0, 0.0, 0.0)), e(node, "Scale", 5.0), e(node, "Mortar Size", 0.02),
                          e(node, "Mortar Smooth", 0.1), e(node, "Bias", 0.0), e(node, "Brick Width", 0.5),
                          e(node, "Row Height", 0.25),
                          params=(("offset", float(node.offset)), ("offset_frequency", int(node.offset_frequency)),
                                  ("squash", float(node.squash)), ("squash_frequency", int(node.squash_frequency)),
                                  ("output", output)), kind=kind)
        if t == "ShaderNodeTexWave":
            vector = self.texture_vector(node)
            output = "fac" if out == "Fac" else "color"
            return N.node("wave", vector, e(node, "Scale", 5.0), e(node, "Distortion", 0.0), e(node, "Detail", 2.0),
                          e(node, "Detail Scale", 1.0), e(node, "Detail Roughness", 0.5), e(node, "Phase Offset", 0.0),
                          params=(("type", node.wave_type), ("bands", node.bands_direction),
                                  ("rings", node.rings_direction), ("profile", node.wave_profile), ("output", output)),
                          kind="f" if output == "fac" else "v")
        if t == "ShaderNodeTexNoise":
            kind = getattr(node, "noise_type", "FBM")
            vector = self.texture_vector(node)
            output = "fac" if out == "Fac" else "color"
            dims = int(node.noise_dimensions[0])
            return N.node("noise", vector, e(node, "W", 0.0), e(node, "Scale", 5.0), e(node, "Detail", 2.0),
                          e(node, "Roughness", 0.5), e(node, "Lacunarity", 2.0), e(node, "Distortion", 0.0),
                          e(node, "Offset", 0.0), e(node, "Gain", 1.0),
                          params=(("dimensions", dims), ("normalize", bool(getattr(node, "normalize", True))),
                                  ("type", kind), ("output", output)), kind="f" if output == "fac" else "v")
        if t == "ShaderNodeTexCoord":
            if out == "UV":
                return N.Attribute("uv:")
            if out in ("Generated", "Object", "Normal"):
                if out == "Object" and node.object is not None:
                    # Relative to another object: its inverse world matrix applied to the position.
                    inv = node.object.matrix_world.inverted_safe()
                    return N.node("transform_point", N.Attribute("position"),
                                  params=(("matrix", tuple(tuple(r) for r in inv)),))
                if node.from_instancer:
                    self.problems.append(f"node '{node.name}': 'From Instancer' is not supported (the instance's own "
                                         "coordinates are used)")
                return N.Attribute({"Generated": "generated", "Object": "object", "Normal": "object_normal"}[out])
            return self._unsupported(node, f"its {out} output is not supported yet (its input's value is used)")
        if t == "ShaderNodeNewGeometry":
            if out in ("Position", "Normal"):
                return N.Attribute(out.lower())
            return self._unsupported(node, f"its {out} output is not supported yet (its input's value is used)")
        if t == "ShaderNodeNormalMap":
            space = node.space
            color = e(node, "Color", (0.5, 0.5, 1.0))
            strength = e(node, "Strength", 1.0)
            base = (color, strength, N.Attribute("normal"), N.Attribute("facing"))
            if space == "TANGENT":
                uv = node.uv_map
                return N.node("normal_map", *base, N.Attribute("smooth_normal"), N.Attribute(f"tangent:{uv}"),
                              N.Attribute(f"tangent_sign:{uv}"), params=(("space", space),))
            if space in ("OBJECT", "BLENDER_OBJECT"):
                return N.node("normal_map", *base, N.Attribute("normal_matrix"), params=(("space", space),))
            return N.node("normal_map", *base, params=(("space", space),))
        if t == "ShaderNodeBump":
            height = self.input(node, "Height", 1.0)
            normal = self.input(node, "Normal", None)
            normal = normal if isinstance(normal, N.Expr) else N.Attribute("normal")
            if not isinstance(height, N.Expr):       # a constant height has no slope
                return normal
            return N.Bump(height, e(node, "Strength", 1.0), e(node, "Distance", 1.0), normal, bool(node.invert))
        if t == "ShaderNodeUVMap":
            return N.Attribute(f"uv:{node.uv_map}")
        if t == "ShaderNodeRGB":
            return c(tuple(node.outputs[0].default_value)[:3])
        if t == "ShaderNodeValue":
            return c(float(node.outputs[0].default_value))
        if t == "ShaderNodeMapping":
            return N.node("mapping", e(node, "Vector", (0.0, 0.0, 0.0)), e(node, "Location", (0.0, 0.0, 0.0)),
                          e(node, "Rotation", (0.0, 0.0, 0.0)), e(node, "Scale", (1.0, 1.0, 1.0)),
                          params=(("type", node.vector_type),))
        if t == "ShaderNodeMix":
            dt = node.data_type
            suffix = {"FLOAT": "Float", "VECTOR": "Vector", "RGBA": "Color"}.get(dt)
            if suffix is None:
                return self._unsupported(node, f"data type {dt}")
            non_uniform = dt == "VECTOR" and node.factor_mode == "NON_UNIFORM"
            fac = e(node, "Factor_Vector" if non_uniform else "Factor_Float", 0.5, identifier=True)
            a = e(node, f"A_{suffix}", 0.0, identifier=True)
            b = e(node, f"B_{suffix}", 0.0, identifier=True)
            if dt == "FLOAT":
                return N.node("mix_float", fac, a, b, params=(("clamp_factor", node.clamp_factor),), kind="f")
            if dt == "VECTOR":
                return N.node("mix_vector", fac, a, b,
                              params=(("clamp_factor", node.clamp_factor), ("non_uniform", non_uniform)))
            return N.node("mix_color", fac, a, b, params=(("blend", node.blend_type), ("clamp_factor", node.clamp_factor),
                                                          ("clamp_result", node.clamp_result)))
        if t == "ShaderNodeMixRGB":
            return N.node("mix_color", e(node, "Fac", 0.5), e(node, "Color1", (0.5, 0.5, 0.5)),
                          e(node, "Color2", (0.5, 0.5, 0.5)),
                          params=(("blend", node.blend_type), ("clamp_factor", True), ("clamp_result", node.use_clamp)))
        if t == "ShaderNodeMath":
            if node.operation not in MATH_OPS:
                return self._unsupported(node, f"operation {node.operation}")
            a, b, cc = (e(node, s, 0.0) for s in node.inputs[:3])
            return N.node("math", a, b, cc, params=(("operation", node.operation), ("clamp", node.use_clamp)), kind="f")
        if t == "ShaderNodeVectorMath":
            op = node.operation
            a, b, cc = (e(node, s, (0.0, 0.0, 0.0)) for s in node.inputs[:3])
            scale = e(node, "Scale", 1.0)
            kind = "f" if op in ("DOT_PRODUCT", "DISTANCE", "LENGTH") else "v"
            if (out == "Value") != (kind == "f"):
                return c(0.0) if out == "Value" else c((0.0, 0.0, 0.0))
            if op in ("REFRACT",):
                return self._unsupported(node, f"operation {op}")
            return N.node("vector_math", a, b, cc, scale, params=(("operation", op),), kind=kind)
        if t == "ShaderNodeInvert":
            return N.node("invert", e(node, "Fac", 1.0), e(node, "Color", (0.0, 0.0, 0.0)))
        if t == "ShaderNodeGamma":
            return N.node("gamma", e(node, "Color", (1.0, 1.0, 1.0)), e(node, "Gamma", 1.0))
        if t == "ShaderNodeBrightContrast":
            return N.node("bright_contrast", e(node, "Color", (1.0, 1.0, 1.0)), e(node, "Bright", 0.0),
                          e(node, "Contrast", 0.0))
        if t == "ShaderNodeHueSaturation":
            return N.node("hsv", e(node, "Hue", 0.5), e(node, "Saturation", 1.0), e(node, "Value", 1.0),
                          e(node, "Fac", 1.0), e(node, "Color", (0.8, 0.8, 0.8)))
        if t == "ShaderNodeValToRGB":
            ramp = node.color_ramp
            table = tuple(tuple(ramp.evaluate(i / 255)) for i in range(256))
            return N.node("ramp", e(node, "Fac", 0.5), params=(("table", table),
                                                               ("interpolate", ramp.interpolation != "CONSTANT"),
                                                               ("output", "alpha" if out == "Alpha" else "color")),
                          kind="f" if out == "Alpha" else "v")
        if t in ("ShaderNodeSeparateXYZ", "ShaderNodeSeparateRGB", "ShaderNodeSeparateColor"):
            idx = {"X": 0, "Y": 1, "Z": 2, "R": 0, "G": 1, "B": 2, "Red": 0, "Green": 1, "Blue": 2}[out]
            if t == "ShaderNodeSeparateXYZ":
                return N.node("separate_xyz", e(node, "Vector", (0.0, 0.0, 0.0)), params=(("index", idx),), kind="f")
            mode = getattr(node, "mode", "RGB")
            return N.node("separate_color", e(node, node.inputs[0], (0.8, 0.8, 0.8)),
                          params=(("mode", mode), ("index", idx)), kind="f")
        if t == "ShaderNodeCombineXYZ":
            return N.node("combine_xyz", e(node, "X", 0.0), e(node, "Y", 0.0), e(node, "Z", 0.0))
        if t in ("ShaderNodeCombineRGB", "ShaderNodeCombineColor"):
            mode = getattr(node, "mode", "RGB")
            return N.node("combine_color", *(e(node, s, 0.0) for s in node.inputs[:3]), params=(("mode", mode),))
        if t == "ShaderNodeClamp":
            return N.node("clamp", e(node, "Value", 1.0), e(node, "Min", 0.0), e(node, "Max", 1.0),
                          params=(("type", node.clamp_type),), kind="f")
        if t == "ShaderNodeMapRange":
            if node.data_type != "FLOAT":
                return self._unsupported(node, f"data type {node.data_type}")
            return N.node("map_range", *(e(node, s, 0.0) for s in
                                         [_by_identifier(node.inputs, i) for i in
                                          ("Value", "From Min", "From Max", "To Min", "To Max", "Steps")]),
                          params=(("type", node.interpolation_type), ("clamp", node.clamp)), kind="f")
        if t == "ShaderNodeRGBToBW":
            return N.node("rgb_to_bw", e(node, "Color", (0.5, 0.5, 0.5)), kind="f")
        return self._unsupported(node)
