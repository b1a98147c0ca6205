"""Closures -> the lobes of each shading point, as Cycles' svm_node_closure_bsdf sets them up.

For one material's closures (closures.Closure) at N shading points, with their inputs evaluated
there, this builds the Lambertian weight and the microfacet lobes (microfacet.MicrofacetLobe rows)
with their closure weights and sample weights, following ``kernel/svm/closure.h``:

* Principled BSDF: the layers from the top down (sheen, coat, metallic, transmission, specular, diffuse),
  each lower layer weighted by what the ones above leave (closure_layering_weight: 1 minus the
  upper layer's albedo, estimated from the lookup tables for this view direction); Specular IOR
  Level rescales F0 and the IOR; Multiscatter GGX adds Cycles' energy compensation (and its
  Fresnel darkening); metals use the F82-tint Fresnel.
* Glass, Refraction, Glossy, Sheen, Diffuse as their nodes set them up.

Not here (the exporter warns): subsurface scattering (rendered as the diffuse layer),
thin film, anisotropy, Oren-Nayar roughness, coat normals.  Cycles' caustics switches drop
reflective / refractive lobes after a diffuse bounce: ``caustics`` (reflective, refractive) says
which are kept for these points.
"""
from __future__ import annotations

from dataclasses import fields

import numpy as np

from . import microfacet as mf
from . import sheen

CLOSURE_WEIGHT_CUTOFF = 1e-5      # Cycles: closures of smaller weight are not set up

F32 = np.float32


def _col(v, n):
    """(n, 3) float64 of a colour input: a constant (float or tuple) or per-point values ((n,) or
    (n, 3) arrays from nodes.evaluate)."""
    if isinstance(v, (tuple, list)):
        return np.tile(np.asarray(v, np.float64)[:3], (n, 1))
    v = np.asarray(v, np.float64)
    if v.ndim == 0:
        return np.full((n, 3), float(v))
    if v.ndim == 1:
        return np.repeat(v[:, None], 3, axis=1)
    return v


def _flt(v, n):
    v = np.asarray(v, np.float64)
    if v.ndim == 0:
        return np.full(n, float(v))
    if v.ndim == 2:
        return v.mean(axis=1)
    return v


def _lobe(n, kind, alpha, ior, fresnel, f0=None, f90=None, exponent=None, b=None, refl=None, trans=None,
          beckmann=False):
    """n MicrofacetLobe rows; unset: f0 0, f90 1, exponent 0, b 0, reflection tint 1, transmission tint 0."""
    return mf.MicrofacetLobe.make(n, kind=kind, alpha=np.clip(alpha, 0, 1), ior=ior, beckmann=beckmann,
                                  fresnel=fresnel, f0=0.0 if f0 is None else f0, f90=1.0 if f90 is None else f90,
                                  exponent=0.0 if exponent is None else exponent, b=0.0 if b is None else b,
                                  refl_tint=1.0 if refl is None else refl, trans_tint=0.0 if trans is None else trans)


def _sheen(n, cos_v, roughness, weight):
    """Cycles' bsdf_sheen_setup for closure weight (n, 3): (lobe, weight times the layer's albedo,
    sample weight); rows without a valid fit get no lobe (weight 0)."""
    a, b, albedo, valid = sheen.setup(cos_v, roughness)
    keep = valid & (np.abs(weight).mean(axis=1) > CLOSURE_WEIGHT_CUTOFF)
    lobe = mf.MicrofacetLobe.make(n, kind=np.where(keep, mf.SHEEN, mf.NO_LOBE), alpha=1.0, ior=1.0,
                                  fresnel=mf.FRESNEL_NONE, ltc_a=a, ltc_b=b)
    scale = np.where(keep, albedo, 0.0)
    return lobe, weight * scale[:, None], np.abs(weight).mean(axis=1) * scale


def _with_energy(lobe, cos_v, fss, weight, sample_weight):
    """Cycles' microfacet_ggx_preserve_energy: the lobe's energy scale, and the Fresnel darkening
    applied to its weight and sample weight."""
    scale, darkening = mf.preserve_energy(lobe, cos_v, fss)
    lobe.energy_scale = np.asarray(scale, F32)
    return weight * darkening, sample_weight * darkening.mean(axis=1)


def _layer(weight, albedo):
    """Cycles' closure_layering_weight: weight * saturate(1 - max(albedo / weight))."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(weight != 0, albedo / np.where(weight != 0, weight, 1), 0)
    return weight * np.clip(1 - ratio.max(axis=1), 0, 1)[:, None]


class Built:
    """What closures add at the points: diffuse weight, and microfacet lobes with their weights."""

    def __init__(self, n):
        self.n = n
        self.diffuse = np.zeros((n, 3))
        self.lobes = []           # (MicrofacetLobe, weight (n, 3), sample weight (n,))

    def add(self, lobe, weight, sample_weight):
        self.lobes.append((lobe, weight, np.abs(sample_weight)))

    def into(self, lob, rows):
        """Write these points' lobes into rows `rows` of bsdf.Lobes `lob` (slots in the order the
        closures added them)."""
        lob.diffuse[rows] = self.diffuse.astype(F32)
        if lob.mf is None:
            return
        lob.sw_diffuse[rows] = self.diffuse.mean(axis=1).astype(F32)
        for j, (lobe, weight, sw) in enumerate(self.lobes):
            for f in fields(lobe):
                getattr(lob.mf, f.name)[rows, j] = getattr(lobe, f.name)
            lob.mf_weight[rows, j] = weight.astype(F32)
            lob.sw_mf[rows, j] = np.where(lobe.kind > 0, sw, 0).astype(F32)


def build(closure, values: dict, weight, cos_v, back, out: Built, caustics=(True, True)):
    """Add one closure at the points: values = its inputs there (closures.DEFAULTS names), weight
    (n,) its mix weight, cos_v (n,) the cosine of the view direction to the normal, back (n,) the
    points seen from their back face."""
    n = out.n
    w = _col(weight, n)
    kind = closure.kind
    multi = closure.distribution == "MULTI_GGX"
    beckmann = closure.distribution == "BECKMANN"
    reflective, refractive = caustics
    if kind == "diffuse":
        out.diffuse += w * np.maximum(_col(values["color"], n), 0)
        return
    rough = np.clip(_flt(values["roughness"], n), 0, 1)
    alpha = rough * rough
    if kind == "sheen":
        out.add(*_sheen(n, cos_v, rough, w * np.maximum(_col(values["color"], n), 0)))
        return
    if kind == "schlick":
        f0 = np.clip(_col(values["f0"], n), 0, 1)
        lobe = _lobe(n, mf.REFLECT, alpha, 1.0, mf.FRESNEL_GENERALIZED_SCHLICK, f0=f0, exponent=np.full(n, 5.0))
        if reflective:
            out.add(lobe, w, w.mean(axis=1) * mf.estimate_albedo(lobe, cos_v).mean(axis=1))
        return
    if kind == "glossy":
        color = np.maximum(_col(values["color"], n), 0)
        lobe = _lobe(n, mf.REFLECT, alpha, 1.0, mf.FRESNEL_NONE, beckmann=beckmann)
        wt = w * color
        sw = wt.mean(axis=1)
        if multi:
            wt, sw = _with_energy(lobe, cos_v, color, wt, sw)
        if reflective:
            out.add(lobe, wt, sw)
        return
    if kind in ("glass", "refraction"):
        color = np.maximum(_col(values["color"], n), 0)
        ior = np.maximum(_flt(values["ior"], n), 1e-5)
        eta = np.where(back, 1 / ior, ior)
        if kind == "refraction":
            if refractive:
                lobe = _lobe(n, mf.REFRACT, alpha, eta, mf.FRESNEL_NONE, beckmann=beckmann)
                out.add(lobe, w * color, (w * color).mean(axis=1))
            return
        if not (reflective or refractive):
            return
        f0 = np.repeat(mf.f0_from_ior(ior)[:, None], 3, axis=1)
        lobe = _lobe(n, mf.GLASS, alpha, eta, mf.FRESNEL_GENERALIZED_SCHLICK, f0=f0, exponent=-ior,
                     refl=color if reflective else np.zeros((n, 3)), trans=color if refractive else np.zeros((n, 3)),
                     beckmann=beckmann)
        sw = w.mean(axis=1) * mf.estimate_albedo(lobe, cos_v).mean(axis=1)
        wt = w
        if multi:
            wt, sw = _with_energy(lobe, cos_v, lobe.trans_tint.astype(np.float64) if refractive else
                                  lobe.refl_tint.astype(np.float64) * mf.fresnel_dielectric_fss(eta)[:, None], wt, sw)
        out.add(lobe, wt, sw)
        return
    assert kind == "principled"
    _principled(values, w, alpha, cos_v, back, out, multi, reflective, refractive)


def _principled(v, w, alpha, cos_v, back, out: Built, multi, reflective, refractive):
    n = out.n
    base = np.maximum(_col(v["base_color"], n), 0)
    clamped = np.minimum(base, 1)
    metallic = np.clip(_flt(v["metallic"], n), 0, 1)
    ior = np.maximum(_flt(v["ior"], n), 1e-5)
    level = np.maximum(_flt(v["specular_ior_level"], n), 0)
    tint = np.maximum(_col(v["specular_tint"], n), 0)
    transmission = np.clip(_flt(v["transmission"], n), 0, 1)
    coat = np.maximum(_flt(v["coat"], n), 0)
    # Sheen (top layer): the layers below keep what its albedo leaves.
    sheen_weight = np.maximum(_flt(v["sheen"], n), 0)
    if np.any(sheen_weight > CLOSURE_WEIGHT_CUTOFF):
        ws = sheen_weight[:, None] * np.maximum(_col(v["sheen_tint"], n), 0) * w
        lobe, ws, sw = _sheen(n, cos_v, np.clip(_flt(v["sheen_roughness"], n), 0, 1), ws)
        out.add(lobe, ws, sw)
        w = _layer(w, ws)
    # Coat: a GGX dielectric, always energy preserving (setup_fresnel_dielectric).
    if np.any(coat > 0):
        c_rough = np.clip(_flt(v["coat_roughness"], n), 0, 1)
        c_ior = np.maximum(_flt(v["coat_ior"], n), 1.0)
        c_tint = np.maximum(_col(v["coat_tint"], n), 0)
        lobe = _lobe(n, mf.REFLECT, c_rough * c_rough, c_ior, mf.FRESNEL_DIELECTRIC)
        wc = coat[:, None] * w
        albedo = mf.estimate_albedo(lobe, cos_v)     # (the energy scale set below does not enter it)
        sw = wc.mean(axis=1) * albedo.mean(axis=1)
        wc, sw = _with_energy(lobe, cos_v, np.repeat(mf.fresnel_dielectric_fss(c_ior)[:, None], 3, axis=1), wc, sw)
        if reflective:
            out.add(lobe, wc, sw)
            w = _layer(w, wc * albedo)
        # Coat tint: Beer's law along the refracted view ray, by the coat weight.
        cos_t = np.sqrt(np.maximum(1 - (1 / c_ior) ** 2 * (1 - cos_v ** 2), 1e-12))
        w = w * (1 + (np.power(np.maximum(c_tint, 1e-12), (1 / cos_t)[:, None]) - 1) * np.minimum(coat, 1)[:, None])
    # Metallic: GGX with the F82-tint Fresnel.
    if np.any(metallic > 0):
        b = mf.fresnel_f82_tint_b(clamped, np.minimum(tint, 1))
        b = np.where(np.all(tint == 1, axis=1)[:, None], 0, b)
        lobe = _lobe(n, mf.REFLECT, alpha, 1.0, mf.FRESNEL_F82_TINT, f0=clamped, b=b)
        wm = metallic[:, None] * w
        sw = wm.mean(axis=1) * mf.estimate_albedo(lobe, cos_v).mean(axis=1)
        if multi:
            wm, sw = _with_energy(lobe, cos_v, mf.fresnel_f82_fss(clamped, b), wm, sw)
        if reflective:
            out.add(lobe, wm, sw)
        w = w * (1 - metallic)[:, None]
    # Transmission: a GGX glass, refraction tinted by sqrt(base colour).
    if np.any(transmission > 0):
        eta_t = np.where(back, 1 / ior, ior)
        f0 = mf.f0_from_ior(ior)[:, None] * tint
        lobe = _lobe(n, mf.GLASS, alpha, eta_t, mf.FRESNEL_GENERALIZED_SCHLICK, f0=f0, exponent=-ior,
                     refl=np.ones((n, 3)) if reflective else np.zeros((n, 3)),
                     trans=np.sqrt(clamped) if refractive else np.zeros((n, 3)))
        wt = transmission[:, None] * w
        sw = wt.mean(axis=1) * mf.estimate_albedo(lobe, cos_v).mean(axis=1)
        if multi:
            wt, sw = _with_energy(lobe, cos_v, lobe.trans_tint.astype(np.float64), wt, sw)
        if reflective or refractive:
            out.add(lobe, wt, sw)
        w = w * (1 - transmission)[:, None]
    # Specular: a GGX dielectric reflection, F0 and IOR adjusted by Specular IOR Level.
    f0 = mf.f0_from_ior(ior)
    adjust = level != 0.5
    f0 = np.where(adjust, f0 * 2 * level, f0)
    eta = np.where(adjust, mf.ior_from_f0(f0), ior)
    eta = np.where(adjust & (ior < 1), 1 / eta, eta)
    has = eta != 1
    if reflective and np.any(has):
        lobe = _lobe(n, mf.REFLECT, alpha, eta, mf.FRESNEL_GENERALIZED_SCHLICK, f0=f0[:, None] * tint, exponent=-eta)
        lobe.kind = np.where(has, lobe.kind, 0).astype(np.int8)
        ws = w * has[:, None]
        albedo = mf.estimate_albedo(lobe, cos_v)     # (the energy scale set below does not enter it)
        sw = ws.mean(axis=1) * albedo.mean(axis=1)
        if multi:
            f0r, fss = mf.f0_from_ior(eta), mf.fresnel_dielectric_fss(eta)
            with np.errstate(divide="ignore", invalid="ignore"):
                s = np.clip(np.where(f0r < 1, (fss - f0r) / (1 - f0r), 0), 0, 1)
            fss_c = lobe.f0.astype(np.float64) + (1 - lobe.f0.astype(np.float64)) * s[:, None]
            ws, sw = _with_energy(lobe, cos_v, fss_c, ws, sw)
        out.add(lobe, ws, sw)
        w = np.where(has[:, None], _layer(w, ws * albedo), w)
    # Diffuse (and subsurface, rendered as diffuse).
    out.diffuse += base * w
