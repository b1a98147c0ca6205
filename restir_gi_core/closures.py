"""The closures a material is made of, as Cycles' BSDF nodes make them (data only: layering.py turns
them into each shading point's lobes, as shading.lobes asks, and bsdf.py evaluates those).

A material is a sum of closures, each scaled by its mix weight (the product of the Mix Shader
factors above it).  The kinds and their parameters (constants or nodes.Expr):

* ``diffuse``: color, roughness (Diffuse BSDF; roughness > 0 is Oren-Nayar in Cycles).
* ``glossy``: color, roughness; distribution (Glossy / Anisotropic BSDF: GGX reflection without
  Fresnel, the colour as weight; Multiscatter GGX adds Cycles' energy compensation).
* ``glass``: color, roughness, ior (Glass BSDF: reflection and refraction with dielectric Fresnel,
  both tinted by the colour).
* ``refraction``: color, roughness, ior (Refraction BSDF: refraction only, no Fresnel).
* ``principled``: the Principled BSDF's inputs by their Cycles meaning (base_color, metallic,
  roughness, ior, specular_ior_level, specular_tint, transmission, coat, coat_roughness, coat_ior,
  coat_tint, sheen, sheen_roughness, sheen_tint), layered at each shading point as Cycles' svm_node_closure_bsdf layers them.
* ``sheen``: color, roughness (Sheen BSDF, Microfiber: the LTC sheen of sheen.py, the colour as weight).
* ``schlick``: f0, roughness: a single-scattering GGX reflection with Schlick's Fresnel from the F0
  tint (the core's plain Material.specular, used by scenes built in code).
"""
from __future__ import annotations

from dataclasses import dataclass, field

KINDS = ("diffuse", "glossy", "glass", "refraction", "principled", "sheen", "schlick")
DISTRIBUTIONS = ("GGX", "MULTI_GGX", "BECKMANN", "ASHIKHMIN_SHIRLEY")

# The inputs of each kind and their values when not given (Blender's socket defaults).
DEFAULTS = {
    "diffuse": {"color": (0.8, 0.8, 0.8), "roughness": 0.0},
    "glossy": {"color": (0.8, 0.8, 0.8), "roughness": 0.5},
    "glass": {"color": (1.0, 1.0, 1.0), "roughness": 0.0, "ior": 1.5},
    "refraction": {"color": (1.0, 1.0, 1.0), "roughness": 0.0, "ior": 1.45},
    "principled": {"base_color": (0.8, 0.8, 0.8), "metallic": 0.0, "roughness": 0.5, "ior": 1.5,
                   "specular_ior_level": 0.5, "specular_tint": (1.0, 1.0, 1.0), "transmission": 0.0,
                   "coat": 0.0, "coat_roughness": 0.03, "coat_ior": 1.5, "coat_tint": (1.0, 1.0, 1.0),
                   "sheen": 0.0, "sheen_roughness": 0.5, "sheen_tint": (1.0, 1.0, 1.0)},
    "sheen": {"color": (0.8, 0.8, 0.8), "roughness": 0.5},
    "schlick": {"f0": (0.04, 0.04, 0.04), "roughness": 0.5},
}


@dataclass(frozen=True, eq=False)
class Closure:
    kind: str
    weight: object = 1.0                         # mix weight: float, colour tuple or nodes.Expr
    params: dict = field(default_factory=dict)   # input name -> float, colour tuple or nodes.Expr
    distribution: str = "MULTI_GGX"

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown closure kind {self.kind!r}")
        if self.distribution not in DISTRIBUTIONS:
            raise ValueError(f"unknown distribution {self.distribution!r}")
        unknown = set(self.params) - set(DEFAULTS[self.kind])
        if unknown:
            raise ValueError(f"{self.kind} closure has no inputs {sorted(unknown)}")

    def param(self, name):
        return self.params.get(name, DEFAULTS[self.kind][name])

    def inputs(self):
        """Every input value, the weight first."""
        return [self.weight] + [self.param(k) for k in DEFAULTS[self.kind]]

    def microfacet_slots(self) -> int:
        """How many microfacet lobes this closure may add at a shading point."""
        if self.kind == "diffuse":
            return 0
        if self.kind != "principled":
            return 1
        return 1 + sum(int(_maybe(self.param(k))) for k in ("metallic", "transmission", "coat", "sheen"))


def _maybe(v) -> bool:
    """The input may be non-zero somewhere (an expression, or a non-zero constant)."""
    if isinstance(v, (int, float)):
        return v > 0
    if isinstance(v, tuple):
        return max(v) > 0
    return True
