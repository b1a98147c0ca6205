"""Blender materials and worlds -> core materials, reading node trees the way Cycles evaluates them.

Supported: Diffuse BSDF, Emission, Principled BSDF (Base Color, Metallic, Roughness, IOR, Specular IOR
Level, Emission Color x Strength), Glossy BSDF, Mix Shader, Add Shader, Reroute.  Fallbacks, as Cycles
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

FALLBACK_GREY = (0.8, 0.8, 0.8)


class _Closure:
    """Linear combination of lobes: diffuse, specular (F0 tint, with a roughness), emission."""

    def __init__(self, diffuse=(0, 0, 0), specular=(0, 0, 0), roughness=0.5, emission=(0, 0, 0)):
        self.diffuse = list(diffuse)
        self.specular = list(specular)
        self.roughness = roughness
        self.emission = list(emission)

    def scaled(self, k):
        return _Closure([k * c for c in self.diffuse], [k * c for c in self.specular], self.roughness,
                        [k * c for c in self.emission])

    def plus(self, other):
        ws, wo = max(self.specular), max(other.specular)
        rough = (self.roughness * ws + other.roughness * wo) / (ws + wo) if ws + wo > 0 else 0.5
        return _Closure([a + b for a, b in zip(self.diffuse, other.diffuse)],
                        [a + b for a, b in zip(self.specular, other.specular)], rough,
                        [a + b for a, b in zip(self.emission, other.emission)])


class _Reader:
    def __init__(self, name):
        self.name = name
        self.problems = []

    def value(self, node, name, default):
        sock = node.inputs.get(name)
        if sock is None:
            return default
        if sock.is_linked:
            self.problems.append(f"input '{name}' of '{node.name}' is linked (textures are not supported yet)")
        v = sock.default_value
        try:
            return tuple(v)[:3]
        except TypeError:
            return float(v)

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
            return _Closure(diffuse=self.value(node, "Color", FALLBACK_GREY))
        if t == "ShaderNodeEmission":
            c = self.value(node, "Color", (1, 1, 1))
            k = self.value(node, "Strength", 1.0)
            return _Closure(emission=[k * x for x in c])
        if t == "ShaderNodeBsdfPrincipled":
            return self.principled(node)
        if t in ("ShaderNodeBsdfGlossy", "ShaderNodeBsdfAnisotropic"):
            return _Closure(specular=self.value(node, "Color", FALLBACK_GREY),
                            roughness=self.value(node, "Roughness", 0.5))
        if t == "ShaderNodeMixShader":
            fac = min(max(self.value(node, "Fac", 0.5), 0.0), 1.0)
            a = self.closure(node.inputs[1], depth + 1)
            b = self.closure(node.inputs[2], depth + 1)
            return a.scaled(1 - fac).plus(b.scaled(fac))
        if t == "ShaderNodeAddShader":
            return self.closure(node.inputs[0], depth + 1).plus(self.closure(node.inputs[1], depth + 1))
        self.problems.append(f"node '{node.name}' ({t}) is not supported: rendered as a diffuse surface")
        for name in ("Color", "Base Color"):
            if name in node.inputs and len(node.inputs[name].default_value) >= 3:
                return _Closure(diffuse=tuple(node.inputs[name].default_value)[:3])
        return _Closure(diffuse=FALLBACK_GREY)

    def principled(self, node) -> _Closure:
        base = self.value(node, "Base Color", FALLBACK_GREY)
        metallic = min(max(self.value(node, "Metallic", 0.0), 0.0), 1.0)
        rough = min(max(self.value(node, "Roughness", 0.5), 0.0), 1.0)
        ior = max(self.value(node, "IOR", 1.5), 1.0)
        level = max(self.value(node, "Specular IOR Level", 0.5), 0.0)
        # Dielectric F0 from the IOR, scaled by Specular IOR Level (0.5 = physical), as in Principled v2.
        f0 = min(((ior - 1) / (ior + 1)) ** 2 * 2 * level, 1.0)
        ecol = self.value(node, "Emission Color", (1, 1, 1))
        estr = self.value(node, "Emission Strength", 0.0)
        trans = self.value(node, "Transmission Weight", 0.0)
        if trans > 0:
            self.problems.append(f"'{node.name}': transmission is not supported (rendered opaque)")
        alpha = self.value(node, "Alpha", 1.0)
        if alpha < 1:
            self.problems.append(f"'{node.name}': alpha is not supported (rendered opaque)")
        spec = [metallic * b + (1 - metallic) * f0 for b in base]
        diffuse = [(1 - metallic) * (1 - f0) * b for b in base]
        return _Closure(diffuse=diffuse, specular=spec, roughness=rough, emission=[estr * c for c in ecol])


def convert_material(mat) -> tuple:
    """bpy Material (or None) -> (core.Material, [warning strings])."""
    if mat is None:
        return core.scene.DEFAULT_MATERIAL, []
    # Blender 5.0 always uses nodes (use_nodes is deprecated and stays True); 4.x may turn them off.
    nt = mat.node_tree if _uses_nodes(mat) else None
    if nt is None:
        return core.Material(mat.name, diffuse=tuple(mat.diffuse_color)[:3]), []
    out = nt.get_output_node("CYCLES") or nt.get_output_node("ALL")
    reader = _Reader(mat.name)
    if out is None:
        return core.Material(mat.name, diffuse=(0, 0, 0)), [f"material '{mat.name}': no Material Output node (black)"]
    c = reader.closure(out.inputs.get("Surface"))
    clamp = [max(0.0, x) for x in c.diffuse]
    m = core.Material(mat.name, diffuse=tuple(min(x, 1.0) for x in clamp), specular=tuple(max(0.0, min(x, 1.0)) for x in c.specular),
                      roughness=float(c.roughness), emission=tuple(max(0.0, x) for x in c.emission))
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
    reader = _Reader(world.name)
    if node.bl_idname in ("ShaderNodeBackground", "ShaderNodeEmission"):
        c = reader.value(node, "Color", (0.05, 0.05, 0.05))
        k = reader.value(node, "Strength", 1.0)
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
