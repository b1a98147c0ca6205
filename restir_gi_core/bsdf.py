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
from .geometry import luminance, orthonormal_basis, put_rows, scale, to_local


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
    transparency: np.ndarray | None = None         # (M, 3) float32 Transparent BSDF weight (constant part)
    transparent: np.ndarray | None = None          # (M,) bool: some of the surface may let light through

    @classmethod
    def from_materials(cls, materials) -> "MaterialTable":
        if not materials:
            z = np.zeros((1, 3), np.float32)
            return cls(z, z, np.zeros(1, np.float32), np.ones(1, np.float32), z, np.zeros(1, np.float32), {},
                       np.zeros(1, bool), z.copy(), np.zeros(1, bool))
        textured = {}
        for i, m in enumerate(materials):
            exprs = {k: getattr(m, k) for k in ("diffuse", "specular", "roughness", "emission", "normal", "transparency")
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
        tra = np.maximum(np.array(column("transparency", (0, 0, 0)), np.float32).reshape(-1, 3), 0)
        transparent = (tra.max(axis=1) > 0) | np.array([isinstance(m.transparency, Expr) for m in materials])
        return cls(dif, spe, has, alpha.astype(np.float32), emi, lobe_choice(dif, spe, has), textured, can_emit,
                   tra, transparent)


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
    # Where a Normal Map or Bump set the shading normal (with_detail; None: nowhere): the
    # interpolated normal and the GGX lobe's normal in the local frame of the shading normal.
    detail: np.ndarray | None = None     # (N,) bool
    n_base: np.ndarray | None = None     # (N, 3) float32
    n_spec: np.ndarray | None = None     # (N, 3) float32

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
        detail = [None if v is None else np.take(v, idx, axis=0) for v in (self.detail, self.n_base, self.n_spec)]
        return Lobes(np.take(self.diffuse, idx, axis=0), np.take(self.specular, idx, axis=0), self.has_spec[idx],
                     self.alpha[idx], self.p_spec[idx], *detail)

    def with_detail(self, surf, t, b, n) -> "Lobes":
        """These lobes with the surface's perturbed normals (tracer.Surface ns_base, ns_spec) in the
        local frame (t, b, n) the shading frame built around its shading normal."""
        if surf.detail is None or self.specular is None:
            return self
        return Lobes(self.diffuse, self.specular, self.has_spec, self.alpha, self.p_spec, surf.detail,
                     to_local(surf.ns_base, t, b, n).astype(np.float32),
                     to_local(surf.ns_spec, t, b, n).astype(np.float32))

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
    if lobes.detail is not None:
        return _evaluate_detail(lobes, wo, wi)
    lobe = diffuse_lobe(wo[:, 2], cos_i)
    above = lobe > 0
    fd = scale(lobes.diffuse, lobe)
    pdf_d = s.cosine_hemisphere_pdf(cos_i).astype(np.float32) * above
    ps = lobes.p_spec
    fs, pdf_s = _spec_eval(lobes, wo, wi)
    f = fd + scale(fs, above)
    pdf = (1 - ps) * pdf_d + ps * pdf_s * above
    return f.astype(np.float32), pdf.astype(np.float32)


def _spec_frame(n: np.ndarray):
    return orthonormal_basis(n)


def _in_frame(v, t, b, n):
    return np.stack([(v * t).sum(axis=1), (v * b).sum(axis=1), (v * n).sum(axis=1)], axis=1).astype(np.float32)


def bump_shadowing(cos_base_i: np.ndarray, cos_base_n: np.ndarray) -> np.ndarray:
    """Cycles' softening of a diffuse lobe whose normal a bump or normal map tilted
    (closure/bsdf.h bump_shadowing_term): the GGX shadowing G1 at the interpolated normal, with an
    alpha^2 of tan^2 of the tilt / 8."""
    cos_i, cos_d = np.abs(cos_base_i), np.abs(cos_base_n)
    with np.errstate(divide="ignore", invalid="ignore"):
        tan2_d = 1 / np.square(cos_d) - 1
        a2 = np.clip(0.125 * tan2_d, 0, 1)
        lam = 0.5 * (np.sqrt(1 + a2 * np.maximum(1 / np.square(cos_i) - 1, 0)) - 1)
        gterm = 1 / (1 + lam)
    out = np.where((cos_d >= 1) | (cos_i >= 1), 1.0, np.where(cos_i < 1e-6, 0.0, gterm))
    return np.where(np.isfinite(out), out, 0).astype(np.float32)


def _evaluate_detail(lobes: Lobes, wo, wi):
    """evaluate() where some rows have a bump- or normal-mapped normal, as Cycles evaluates them:
    the diffuse lobe at the tilted normal (no test of wo against it), softened by bump_shadowing;
    the GGX lobe at its own normal n_spec, weighted by the cosine to that normal; and no light
    through the interpolated surface (Cycles rejects directions on the other side of it than the
    tilted normal says).  Directions below the shading normal get nothing (the integrators weigh
    by its cosine), where Cycles still counts a GGX lobe tilted above them."""
    d = lobes.detail
    cos_i = wi[:, 2]
    nb = lobes.n_base
    cos_bi = (nb * wi).sum(axis=1)
    diffuse_ok = np.where(d, cos_i > 0, (cos_i > 0) & (wo[:, 2] > 0))
    lobe = diffuse_ok * np.float32(s.INV_PI)
    soft = np.where(d, bump_shadowing(cos_bi, nb[:, 2]) * ~(cos_bi * nb[:, 2] * cos_i < 0), 1)
    fd = scale(lobes.diffuse, lobe * soft)
    pdf_d = s.cosine_hemisphere_pdf(cos_i).astype(np.float32) * diffuse_ok
    # The GGX lobe in the frame of its own normal (the shading normal where nothing tilted it).
    n_spec = np.where(d[:, None], lobes.n_spec, np.array([0, 0, 1], np.float32))
    t2, b2 = _spec_frame(n_spec)
    fs, pdf_s = _spec_eval(lobes, _in_frame(wo, t2, b2, n_spec), _in_frame(wi, t2, b2, n_spec))
    cos_si = (n_spec * wi).sum(axis=1)
    spec_ok = np.where(d, ~(cos_bi * (nb * n_spec).sum(axis=1) * cos_si < 0), cos_i > 0)
    # Cycles weighs each lobe by the cosine to its own normal; the integrators multiply f by the
    # cosine to the shading normal, so the GGX value is rescaled by their ratio.
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(d & (cos_i > 0), np.maximum(cos_si, 0) / np.where(cos_i > 0, cos_i, 1), 1)
    ps = lobes.p_spec
    f = fd + scale(fs, spec_ok * np.where(d & ~(cos_i > 0), 0, ratio))
    pdf = (1 - ps) * pdf_d + ps * pdf_s * np.where(d, 1, diffuse_ok)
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
            if lobes.detail is not None:      # sampled around the lobe's own normal
                n_k = np.where(lobes.detail[k, None], np.take(lobes.n_spec, k, axis=0), np.array([0, 0, 1], np.float32))
                t2, b2 = _spec_frame(n_k)
                wo2 = _in_frame(wo_k, t2, b2, n_k)
                m = s.ggx_sample_vndf(wo2, lobes.alpha[k], u[k, 1], u[k, 2])
                w2 = s.reflect(wo2, m)
                put_rows(wi, k, (w2[:, :1] * t2 + w2[:, 1:2] * b2 + w2[:, 2:] * n_k).astype(np.float32))
            else:
                m = s.ggx_sample_vndf(wo_k, lobes.alpha[k], u[k, 1], u[k, 2])
                put_rows(wi, k, s.reflect(wo_k, m).astype(np.float32))
    f, pdf = evaluate(lobes, wo, wi, glossy)
    below = wi[:, 2] <= 0
    if lobes.detail is not None:     # a tilted GGX lobe may reflect below the diffuse normal
        below &= ~lobes.detail
    bad = ~(pdf > 0) | below
    pdf = np.where(bad, 0, pdf).astype(np.float32)
    return wi, f, pdf
