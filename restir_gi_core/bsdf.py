"""Surface scattering: a Lambertian lobe plus an optional GGX specular lobe, per shading point.

All directions are in the local shading frame (+Z = shading normal, already flipped to the side of
wo, so surfaces are two-sided as in Cycles).  The specular lobe is single-scattering GGX with
height-correlated Smith masking and a Schlick Fresnel from the material's F0 tint; it is multiplied
by a 0/1 lobe mask, so a material without a specular lobe gives exactly the Lambert result whether or
not the glossy stage runs (the effects-plan parity test relies on that).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import sampling as s
from .nodes import Expr
from .geometry import luminance, put_rows, scale


@dataclass
class MaterialTable:
    """Materials as arrays indexed by material id.  An input that varies over the surface (a
    nodes.Expr) is kept in `textured` instead and evaluated per shading point (shading.py); its
    table entry is then a placeholder: 0, a GGX lobe that may exist (has_spec 1), roughness 0.5."""
    diffuse: np.ndarray    # (M, 3) float32
    specular: np.ndarray   # (M, 3) float32 F0 tint
    has_spec: np.ndarray   # (M,) float32 0/1: the material may have a GGX lobe
    alpha: np.ndarray      # (M,) float32 GGX alpha
    emission: np.ndarray   # (M, 3) float32 radiance (the constant part: what light sampling knows)
    p_spec: np.ndarray     # (M,) float32 probability of sampling the specular lobe
    textured: dict = field(default_factory=dict)   # material id -> {input name: nodes.Expr}
    can_emit: np.ndarray | None = None             # (M,) bool: constant or textured emission

    @classmethod
    def from_materials(cls, materials) -> "MaterialTable":
        if not materials:
            z = np.zeros((1, 3), np.float32)
            return cls(z, z, np.zeros(1, np.float32), np.ones(1, np.float32), z, np.zeros(1, np.float32), {},
                       np.zeros(1, bool))
        textured = {}
        for i, m in enumerate(materials):
            exprs = {k: getattr(m, k) for k in ("diffuse", "specular", "roughness", "emission")
                     if isinstance(getattr(m, k), Expr)}
            if exprs:
                textured[i] = exprs

        def column(name, placeholder):
            return [placeholder if isinstance(getattr(m, name), Expr) else getattr(m, name) for m in materials]
        dif = np.array(column("diffuse", (0, 0, 0)), np.float32).reshape(-1, 3)
        spe = np.array(column("specular", (0, 0, 0)), np.float32).reshape(-1, 3)
        has = ((spe.max(axis=1) > 0) | np.array([isinstance(m.specular, Expr) for m in materials])).astype(np.float32)
        alpha = s.ggx_alpha(np.array(column("roughness", 0.5), np.float32))
        emi = np.array(column("emission", (0, 0, 0)), np.float32).reshape(-1, 3)
        can_emit = (emi.max(axis=1) > 0) | np.array([isinstance(m.emission, Expr) for m in materials])
        return cls(dif, spe, has, alpha.astype(np.float32), emi, lobe_choice(dif, spe, has), textured, can_emit)


def lobe_choice(diffuse: np.ndarray, specular: np.ndarray, has_spec: np.ndarray) -> np.ndarray:
    """Probability of sampling the GGX lobe: in proportion to albedo (Fresnel at normal incidence
    stands in for the specular albedo).  A sampling choice only: the estimator stays unbiased for
    any value."""
    wd = luminance(diffuse)
    ws = luminance(specular) * has_spec
    tot = wd + ws
    return np.where(tot > 0, ws / np.where(tot > 0, tot, 1), 0).astype(np.float32)


@dataclass
class Lobes:
    """The BSDF at a set of shading points, one row each: what their materials' inputs evaluate to
    there (shading.lobes).  Without the glossy stage only the diffuse albedo is kept (the other
    fields are None)."""
    diffuse: np.ndarray                  # (N, 3) float32 Lambertian albedo
    specular: np.ndarray | None = None   # (N, 3) float32 F0 tint of the GGX lobe
    has_spec: np.ndarray | None = None   # (N,) float32 0/1 lobe mask
    alpha: np.ndarray | None = None      # (N,) float32 GGX alpha
    p_spec: np.ndarray | None = None     # (N,) float32 probability of sampling the GGX lobe

    @classmethod
    def of_materials(cls, mt: MaterialTable, mat: np.ndarray, glossy: bool = True) -> "Lobes":
        """The constant lobes of materials mat."""
        d = np.take(mt.diffuse, mat, axis=0)
        if not glossy:
            return cls(d)
        return cls(d, np.take(mt.specular, mat, axis=0), mt.has_spec[mat], mt.alpha[mat], mt.p_spec[mat])

    @classmethod
    def zeros(cls, n: int, glossy: bool = True) -> "Lobes":
        """n rows of no scattering at all (black, no GGX lobe)."""
        z3 = np.zeros((n, 3), np.float32)
        if not glossy:
            return cls(z3)
        z = np.zeros(n, np.float32)
        return cls(z3, z3.copy(), z, np.ones(n, np.float32), z.copy())

    def take(self, idx, lean: bool = False) -> "Lobes":
        """Rows idx; lean: the diffuse albedo only."""
        if lean or self.specular is None:
            return Lobes(np.take(self.diffuse, idx, axis=0))
        return Lobes(np.take(self.diffuse, idx, axis=0), np.take(self.specular, idx, axis=0), self.has_spec[idx],
                     self.alpha[idx], self.p_spec[idx])

    def roughness_at_least(self, roughness: float) -> np.ndarray:
        """(N,) bool: no GGX lobe, or one at least this rough (Blender roughness, alpha = r^2)."""
        if self.has_spec is None:
            return np.ones(len(self.diffuse), bool)
        return (self.has_spec == 0) | (self.alpha >= roughness ** 2)


def _fresnel_schlick(f0: np.ndarray, cos_d: np.ndarray) -> np.ndarray:
    m = np.clip(1 - cos_d, 0, 1)
    m5 = (m * m) * (m * m) * m
    return f0 + (1 - f0) * m5[:, None]


def _spec_eval(lobes: Lobes, wo, wi):
    alpha = lobes.alpha
    h = wo + wi
    hl = np.linalg.norm(h, axis=1)
    h = h / np.where(hl > 0, hl, 1)[:, None]
    cos_o = wo[:, 2]
    cos_i = wi[:, 2]
    ok = (cos_o > 0) & (cos_i > 0) & (hl > 0)
    d = s.ggx_d(h[:, 2], alpha)
    g2 = s.ggx_g2(cos_o, cos_i, alpha)
    f = _fresnel_schlick(lobes.specular, np.sum(wo * h, axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        val = (d * g2 / (4 * cos_o * cos_i))
    val = np.where(ok & np.isfinite(val), val, 0).astype(np.float32)
    fs = scale(f, val * lobes.has_spec)
    pdf = s.ggx_reflect_pdf(wo, wi, alpha).astype(np.float32)
    return fs, pdf


def diffuse_lobe(cos_o: np.ndarray, cos_i: np.ndarray) -> np.ndarray:
    """The Lambertian lobe without its albedo: 1/pi where both directions are above the surface."""
    return ((cos_i > 0) & (cos_o > 0)) * np.float32(s.INV_PI)


def evaluate_diffuse(lobes: Lobes, cos_o: np.ndarray, cos_i: np.ndarray):
    """evaluate() of the diffuse lobe alone (no glossy material in the scene), from the two cosines
    to the shading normal: no local frame needed."""
    lobe = diffuse_lobe(cos_o, cos_i)
    above = lobe > 0
    fd = scale(lobes.diffuse, lobe)
    pdf_d = s.cosine_hemisphere_pdf(cos_i).astype(np.float32) * above
    return fd.astype(np.float32), pdf_d.astype(np.float32)


def evaluate(lobes: Lobes, wo: np.ndarray, wi: np.ndarray, glossy: bool = True):
    """BSDF value f (N, 3) and the sampling pdf of wi (solid angle, N) for local wo, wi."""
    cos_i = wi[:, 2]
    if not glossy:
        return evaluate_diffuse(lobes, wo[:, 2], cos_i)
    lobe = diffuse_lobe(wo[:, 2], cos_i)
    above = lobe > 0
    fd = scale(lobes.diffuse, lobe)
    pdf_d = s.cosine_hemisphere_pdf(cos_i).astype(np.float32) * above
    ps = lobes.p_spec
    fs, pdf_s = _spec_eval(lobes, wo, wi)
    f = fd + scale(fs, above)
    pdf = (1 - ps) * pdf_d + ps * pdf_s * above
    return f.astype(np.float32), pdf.astype(np.float32)


def sample(lobes: Lobes, wo: np.ndarray, u: np.ndarray, glossy: bool = True):
    """Sample wi from the lobe mixture. u: (N, 3) uniforms (lobe choice, 2D direction).

    Returns (wi local, f, pdf); rows with pdf 0 are dead paths.
    """
    wi = s.cosine_hemisphere(u[:, 1], u[:, 2]).astype(np.float32)
    if glossy:
        pick_spec = u[:, 0] < lobes.p_spec
        if pick_spec.any():
            k = np.flatnonzero(pick_spec)
            wo_k = np.take(wo, k, axis=0)
            m = s.ggx_sample_vndf(wo_k, lobes.alpha[k], u[k, 1], u[k, 2])
            put_rows(wi, k, s.reflect(wo_k, m).astype(np.float32))
    f, pdf = evaluate(lobes, wo, wi, glossy)
    bad = ~(pdf > 0) | (wi[:, 2] <= 0)
    pdf = np.where(bad, 0, pdf).astype(np.float32)
    return wi, f, pdf
