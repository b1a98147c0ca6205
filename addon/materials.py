"""Blender materials and worlds -> core materials, reading node trees the way Cycles evaluates them.

Supported: Diffuse BSDF, Emission, Transparent BSDF, Principled BSDF (its layers as Cycles stacks them: sheen, coat,
metallic, transmission, specular, diffuse; Alpha, Emission, Normal), Glossy, Glass, Refraction and Sheen BSDF, Mix
Shader, Add Shader, Reroute, with inputs linked to the nodes shader_nodes.py reads.  Fallbacks, as Cycles
does them (``blender/shader.cpp``): a material without nodes (no node tree, or ``use_nodes`` off,
which Blender 4.x allows) -> Diffuse with its viewport colour ``diffuse_color``; no material -> the
default grey surface; a world without nodes -> ``world.color``.  Anything else (an unsupported node, a texture plugged into an
input) uses the documented fallback below and records one warning per material, never an error:

* unsupported shader node -> Diffuse with its "Color"/"Base Color" input if it has one, else grey 0.8;
* a linked (textured) input -> the socket's own default value.
"""
from __future__ import annotations

import math

import bpy

from ._core import core
from .images import Images
from .shader_nodes import NodeReader

N = core.nodes
CL = core.closures

FALLBACK_GREY = (0.8, 0.8, 0.8)


def _is_expr(x) -> bool:
    return isinstance(x, N.Expr)


def _expr(x):
    return x if _is_expr(x) else N.const(x)


def _mul(a, b):
    """a * b of floats, colours (tuples) or expressions; constants stay python numbers."""
    if _is_expr(a) or _is_expr(b):
        return N.arith("mul", _expr(a), _expr(b))
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return a * b
    if isinstance(a, (int, float)):
        return tuple(a * c for c in b)
    if isinstance(b, (int, float)):
        return tuple(c * b for c in a)
    return tuple(x * y for x, y in zip(a, b))


def _add(a, b):
    if _is_expr(a) or _is_expr(b):
        return N.arith("add", _expr(a), _expr(b))
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return a + b
    return tuple(x + y for x, y in zip(a, b))


def _one_minus(a):
    return N.arith("sub", N.const(1.0), a) if _is_expr(a) else 1 - a


def _clamp01(a):
    if _is_expr(a):
        return N.node("clamp", a, N.const(0.0), N.const(1.0), params=(("type", "MINMAX"),), kind="f")
    return min(max(a, 0.0), 1.0)


class _Closure:
    """A sum of closures (core closures.Closure, each with its mix weight), plus the material-level
    parts: emission, the Transparent BSDF weight and the Normal input.  Weights and inputs are
    python values or, where a node tree drives them, core node expressions."""

    def __init__(self, closures=(), emission=(0, 0, 0), transparent=(0, 0, 0), normal=None, scatters=None):
        self.closures = list(closures)
        self.emission = emission if _is_expr(emission) else tuple(emission)
        self.transparent = transparent if _is_expr(transparent) else tuple(transparent)   # Transparent BSDF weight
        self.normal = normal                # None: the interpolated normal; else an Expr (Normal input)
        # The BSDF closures in this sum, by their normal (None or the Expr), to tell when they differ.
        self.scatters = scatters if scatters is not None else ([normal] if self.closures else [])

    def scaled(self, k):
        cs = [CL.Closure(c.kind, _mul(k, c.weight), c.params, c.distribution) for c in self.closures]
        return _Closure(cs, _mul(k, self.emission), _mul(k, self.transparent), self.normal, self.scatters)

    def normals_differ(self) -> bool:
        """Two of the summed BSDFs shade with different normals (one material keeps one normal)."""
        return len({id(n) for n in self.scatters}) > 1

    def plus(self, other):
        return _Closure(self.closures + other.closures, _add(self.emission, other.emission),
                        _add(self.transparent, other.transparent),
                        self.normal if self.normal is not None else other.normal, self.scatters + other.scatters)


# Principled BSDF sockets -> closures.DEFAULTS["principled"] names.
PRINCIPLED_INPUTS = (("Base Color", "base_color"), ("Metallic", "metallic"), ("Roughness", "roughness"),
                     ("IOR", "ior"), ("Specular IOR Level", "specular_ior_level"), ("Specular Tint", "specular_tint"),
                     ("Transmission Weight", "transmission"), ("Coat Weight", "coat"),
                     ("Coat Roughness", "coat_roughness"), ("Coat IOR", "coat_ior"), ("Coat Tint", "coat_tint"),
                     ("Sheen Weight", "sheen"), ("Sheen Roughness", "sheen_roughness"), ("Sheen Tint", "sheen_tint"))
DISTRIBUTIONS = {"GGX": "GGX", "MULTI_GGX": "MULTI_GGX", "BECKMANN": "BECKMANN", "SHARP": "GGX",
                 "ASHIKHMIN_SHIRLEY": "GGX"}


class _Reader:
    def __init__(self, name, images: Images, tree=None):
        self.name = name
        self.problems = []
        self.nodes = NodeReader(images, self.problems, tree)

    def value(self, node, name, default):
        """An input as a python value, or a node expression when it is linked."""
        return self.nodes.input(node, name, default)

    def constant(self, node, name, default):
        """An input the core needs as a constant: linked, its socket's own value is used."""
        v = self.value(node, name, default)
        if _is_expr(v):
            self.problems.append(f"input '{name}' of '{node.name}' cannot vary over the surface yet (its value is used)")
            sock = node.inputs.get(name)
            return _socket_value(sock) if sock is not None else default
        return v

    def normal(self, node):
        """A BSDF's Normal input: None unlinked (the interpolated normal), else its expression."""
        v = self.value(node, "Normal", None)
        return v if _is_expr(v) else None

    def distribution(self, node):
        d = getattr(node, "distribution", "MULTI_GGX")
        if d == "ASHIKHMIN_SHIRLEY":
            self.problems.append(f"'{node.name}': the Ashikhmin-Shirley distribution is rendered as GGX")
        return DISTRIBUTIONS.get(d, "MULTI_GGX")

    def unsupported_if_set(self, node, name, what, default=0.0):
        """One warning when an input we do not render is not at its neutral value."""
        v = self.value(node, name, default)
        if _is_expr(v) or (v != default if isinstance(v, float) else tuple(v) != tuple(default)):
            self.problems.append(f"'{node.name}': {what}")

    def bsdf(self, node, kind, inputs, **kw):
        params = {key: self.value(node, sock, CL.DEFAULTS[kind][key]) for sock, key in inputs}
        return _Closure([CL.Closure(kind, 1.0, params, **kw)], normal=self.normal(node))

    def closure(self, socket, depth=0) -> _Closure:
        if socket is None or not socket.is_linked or depth > 64:
            return _Closure()
        link = socket.links[0]
        if not link.is_valid or link.is_muted:
            return _Closure()
        node = link.from_node
        t = node.bl_idname
        if t == "NodeReroute":
            return self.closure(node.inputs[0], depth + 1)
        if t == "ShaderNodeBsdfDiffuse":
            self.unsupported_if_set(node, "Roughness", "Oren-Nayar roughness is not supported (Lambertian)")
            return self.bsdf(node, "diffuse", (("Color", "color"),))
        if t == "ShaderNodeBsdfTransparent":
            return _Closure(transparent=self.value(node, "Color", (1, 1, 1)))
        if t == "ShaderNodeEmission":
            c = self.value(node, "Color", (1, 1, 1))
            k = self.value(node, "Strength", 1.0)
            return _Closure(emission=_mul(k, c))
        if t == "ShaderNodeBsdfPrincipled":
            return self.principled(node)
        if t in ("ShaderNodeBsdfGlossy", "ShaderNodeBsdfAnisotropic"):
            if "Anisotropy" in node.inputs:
                self.unsupported_if_set(node, "Anisotropy", "anisotropy is not supported (isotropic)")
            return self.bsdf(node, "glossy", (("Color", "color"), ("Roughness", "roughness")),
                             distribution=self.distribution(node))
        if t == "ShaderNodeBsdfSheen":
            if getattr(node, "distribution", "MICROFIBER") != "MICROFIBER":
                self.problems.append(f"'{node.name}': the Ashikhmin sheen is rendered as Microfiber sheen")
            return self.bsdf(node, "sheen", (("Color", "color"), ("Roughness", "roughness")))
        if t in ("ShaderNodeBsdfGlass", "ShaderNodeBsdfRefraction"):
            if "Thin Film Thickness" in node.inputs:
                self.unsupported_if_set(node, "Thin Film Thickness", "thin film is not supported")
            return self.bsdf(node, "glass" if t == "ShaderNodeBsdfGlass" else "refraction",
                             (("Color", "color"), ("Roughness", "roughness"), ("IOR", "ior")),
                             distribution=self.distribution(node))
        if t == "ShaderNodeMixShader":
            fac = _clamp01(self.value(node, "Fac", 0.5))
            a = self.closure(node.inputs[1], depth + 1)
            b = self.closure(node.inputs[2], depth + 1)
            return a.scaled(_one_minus(fac)).plus(b.scaled(fac))
        if t == "ShaderNodeAddShader":
            return self.closure(node.inputs[0], depth + 1).plus(self.closure(node.inputs[1], depth + 1))
        self.problems.append(f"node '{node.name}' ({t}) is not supported: rendered as a diffuse surface")
        for name in ("Color", "Base Color"):
            if name in node.inputs and len(node.inputs[name].default_value) >= 3:
                return _Closure([CL.Closure("diffuse", 1.0, {"color": tuple(node.inputs[name].default_value)[:3]})])
        return _Closure([CL.Closure("diffuse", 1.0, {"color": FALLBACK_GREY})])

    def principled(self, node) -> _Closure:
        for sock, what, neutral in (("Subsurface Weight", "subsurface scattering is rendered as diffuse", 0.0),
                                    ("Thin Film Thickness", "thin film is not supported", 0.0),
                                    ("Anisotropic", "anisotropy is not supported (isotropic)", 0.0),
                                    ("Diffuse Roughness", "Oren-Nayar roughness is not supported (Lambertian)", 0.0)):
            if sock in node.inputs:
                self.unsupported_if_set(node, sock, what, neutral)
        if "Coat Normal" in node.inputs and node.inputs["Coat Normal"].is_linked:
            self.problems.append(f"'{node.name}': a separate coat normal is not supported (the Normal input is used)")
        c = self.bsdf(node, "principled", [(s, k) for s, k in PRINCIPLED_INPUTS if s in node.inputs],
                      distribution=self.distribution(node))
        ecol = self.value(node, "Emission Color", (1, 1, 1))
        estr = self.value(node, "Emission Strength", 0.0)
        c.emission = _mul(estr, ecol)
        if _is_expr(estr) or estr != 0:
            layered = [self.value(node, sock, 0.0) for sock in ("Coat Weight", "Sheen Weight") if sock in node.inputs]
            if any(_is_expr(v) or v > 0 for v in layered):
                # Cycles dims emission by what the coat and sheen layers reflect (view-dependent).
                self.problems.append(f"'{node.name}': emission is not dimmed by the coat and sheen layers above it")
        alpha = _clamp01(self.value(node, "Alpha", 1.0))
        if _is_expr(alpha) or alpha < 1:
            # Cycles: a Transparent BSDF of weight 1 - Alpha, everything else scaled by Alpha.
            c = c.scaled(alpha).plus(_Closure(transparent=_mul(_one_minus(alpha), (1.0, 1.0, 1.0))))
        return c


def _socket_value(sock):
    v = sock.default_value
    try:
        return tuple(v)[:3]
    except TypeError:
        return float(v)


def _final(x, lo, hi):
    """A closure field as the core Material holds it: clamped constants, or the expression (the
    core clamps those per shading point)."""
    if _is_expr(x):
        return x
    if isinstance(x, (int, float)):
        return float(x)
    return tuple(min(max(lo, c), hi) for c in x)


def convert_material(mat, images: Images | None = None) -> tuple:
    """bpy Material (or None) -> (core.Material, [warning strings]); images: the export's image
    collection that textured inputs add to (a throw-away one if None)."""
    if mat is None:
        return core.scene.DEFAULT_MATERIAL, []
    # Blender 5.0 always uses nodes (use_nodes is deprecated and stays True); 4.x may turn them off.
    nt = mat.node_tree if _uses_nodes(mat) else None
    if nt is None:
        return core.Material(mat.name, diffuse=tuple(mat.diffuse_color)[:3]), []
    out = nt.get_output_node("CYCLES") or nt.get_output_node("ALL")
    reader = _Reader(mat.name, images if images is not None else Images(1, []), nt)
    if out is None:
        return core.Material(mat.name, diffuse=(0, 0, 0)), [f"material '{mat.name}': no Material Output node (black)"]
    c = reader.closure(out.inputs.get("Surface"))
    if c.normals_differ():
        reader.problems.append("its BSDFs have different Normal inputs: all of them use one of those normals")
    m = core.Material(mat.name, closures=tuple(c.closures), diffuse=(0.0, 0.0, 0.0), emission=_final(c.emission, 0.0, float("inf")),
                      normal=c.normal, transparency=_final(c.transparent, 0.0, float("inf")))
    warnings = [f"material '{mat.name}': " + "; ".join(sorted(set(reader.problems)))] if reader.problems else []
    return m, warnings


def convert_world(world) -> tuple:
    """bpy World (or None) -> (core.World, [warnings]). Background Color x Strength, else world.color."""
    if world is None:
        return core.World((0.0, 0.0, 0.0)), []
    nt = world.node_tree if _uses_nodes(world) else None
    if nt is None:
        return core.World(tuple(world.color)[:3]), []
    out = nt.get_output_node("CYCLES") or nt.get_output_node("ALL")
    if out is None or not out.inputs["Surface"].is_linked:
        return core.World((0.0, 0.0, 0.0)), []
    node = out.inputs["Surface"].links[0].from_node
    reader = _Reader(world.name, Images(1, []))
    if node.bl_idname in ("ShaderNodeBackground", "ShaderNodeEmission"):
        c = reader.constant(node, "Color", (0.05, 0.05, 0.05))
        k = reader.constant(node, "Strength", 1.0)
        color = tuple(max(0.0, k * x) for x in c)
    else:
        reader.problems.append(f"node '{node.name}' ({node.bl_idname}) is not supported: world colour used")
        color = tuple(world.color)[:3]
    warnings = [f"world '{world.name}': " + "; ".join(reader.problems)] if reader.problems else []
    return core.World(color), warnings


def _uses_nodes(id_data) -> bool:
    """use_nodes of a material or world, without touching the property where it is deprecated."""
    if bpy.app.version >= (5, 0, 0):
        return True
    return bool(getattr(id_data, "use_nodes", True))


def light_strength(light) -> tuple:
    """Cycles: colour x (temperature colour) x energy x 2^exposure (blender/light.cpp)."""
    k = light.energy * math.pow(2.0, getattr(light, "exposure", 0.0))
    return tuple(k * c for c in light.color)
