"""Surface scattering at a set of shading points, as Cycles' closures scatter (``kernel/closure/``).

Each point holds a Lambertian lobe (its Diffuse closures summed) and K microfacet lobes
(microfacet.MicrofacetLobe, stacked (N, K)), each with its closure weight and its sample weight
(Cycles' sample_weight: the closure's mean weight times its estimated albedo).  BSDF values are
Cycles' evals: the BSDF times the cosine to the lobe's normal, so a path's weight is value / pdf.
The pdf is the one-sample mixture of the lobes' pdfs by their sample weights, as Cycles' MIS uses.
Singular (perfectly smooth) lobes are sampled only: a path that takes one has delta = True.

Directions are local to the shading frame (+Z = shading normal on the side of wo: surfaces are
two-sided, as in Cycles).  Where a Normal Map or Bump tilted the normal (detail), the microfacet
lobes use their own normal n_spec (Cycles' ensure_valid_specular_reflection) and the diffuse lobe
is softened by Cycles' bump shadowing term.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, fields

import numpy as np

from . import closures as cl
from . import layering
from . import microfacet as mf
from . import nodes
from . import sampling as s
from . import sheen
from .geometry import dot, orthonormal_basis, put_rows, scale, to_local
from .nodes import Expr

F32 = np.float32


def material_closures(m) -> tuple:
    """A core Material's closures: its own, or the ones its plain inputs describe (a Diffuse, and
    a Schlick GGX lobe where it has a specular tint)."""
    if m.closures is not None:
        return tuple(m.closures)
    out = []
    if isinstance(m.diffuse, Expr) or max(m.diffuse) > 0:
        out.append(cl.Closure("diffuse", params={"color": m.diffuse}))
    if isinstance(m.specular, Expr) or max(m.specular) > 0:
        out.append(cl.Closure("schlick", params={"f0": m.specular, "roughness": m.roughness}))
    return tuple(out)


def _describe(v) -> str:
    return nodes.describe(v) if isinstance(v, Expr) else repr(v)


@dataclass
class MaterialTable:
    """The scene's materials as the shading stages read them: each material's closures, and its
    material-level inputs (emission, transparency, normal) as a constant table plus, where they
    vary over the surface, expressions (`textured`)."""
    closures: list                     # per material: tuple of closures.Closure
    emission: np.ndarray               # (M, 3) float32 radiance (the constant part: what light sampling knows)
    transparency: np.ndarray           # (M, 3) float32 Transparent BSDF weight (constant part)
    textured: dict = field(default_factory=dict)   # material id -> {input: nodes.Expr} (emission, transparency, normal)
    can_emit: np.ndarray | None = None             # (M,) bool: constant or textured emission
    transparent: np.ndarray | None = None          # (M,) bool: some of the surface may let light through
    slots: int = 0                                  # microfacet lobes the largest material needs
    has_microfacet: np.ndarray | None = None        # (M,) bool
    transmissive: np.ndarray | None = None          # (M,) bool: has a glass or refraction lobe
    varying: np.ndarray | None = None               # (M,) bool: some closure input is an expression

    @classmethod
    def from_materials(cls, materials) -> "MaterialTable":
        materials = list(materials)
        if not materials:      # one black material, so that material id 0 always exists
            z, f = np.zeros((1, 3), F32), np.zeros(1, bool)
            return cls([()], z, z.copy(), {}, f, f.copy(), 0, f.copy(), f.copy(), f.copy())
        closures = [material_closures(m) for m in materials]
        textured = {}
        for i, m in enumerate(materials):
            exprs = {k: getattr(m, k) for k in ("emission", "normal", "transparency") if isinstance(getattr(m, k), Expr)}
            if exprs:
                textured[i] = exprs

        def column(name):
            return np.array([(0.0, 0.0, 0.0) if isinstance(getattr(m, name), Expr) else getattr(m, name)
                             for m in materials], np.float32).reshape(-1, 3)
        emi = np.maximum(column("emission"), 0)
        tra = np.maximum(column("transparency"), 0)
        can_emit = (emi.max(axis=1) > 0) | np.array([isinstance(m.emission, Expr) for m in materials], bool)
        transparent = (tra.max(axis=1) > 0) | np.array([isinstance(m.transparency, Expr) for m in materials], bool)
        slots = [sum(c.microfacet_slots() for c in cs) for cs in closures]
        has_mf = np.array([k > 0 for k in slots], bool)
        trans = np.array([any(c.kind in ("glass", "refraction") or (c.kind == "principled" and
                                                                     cl._maybe(c.param("transmission")))
                              for c in cs) for cs in closures], bool)
        varying = np.array([any(isinstance(x, Expr) for c in cs for x in c.inputs()) for cs in closures], bool)
        return cls(closures, emi, tra, textured, can_emit, transparent, max(slots, default=0), has_mf, trans, varying)

    def signature(self) -> bytes:
        """A hash of everything the materials scatter and emit (history.lighting_signature)."""
        h = hashlib.sha1()
        for cs in self.closures:
            h.update(repr([(c.kind, c.distribution, _describe(c.weight),
                            sorted((k, _describe(v)) for k, v in c.params.items())) for c in cs]).encode())
        for a in (self.emission, self.transparency):
            h.update(np.ascontiguousarray(a).tobytes())
        for m, inputs in sorted(self.textured.items()):
            h.update(repr((m, {k: nodes.describe(e) for k, e in sorted(inputs.items())})).encode())
        return h.digest()


def _stack_zeros(n, k) -> mf.MicrofacetLobe:
    z3 = np.zeros((n, k, 3), F32)
    return mf.MicrofacetLobe(kind=np.zeros((n, k), np.int8), beckmann=np.zeros((n, k), bool),
                             alpha=np.ones((n, k), F32), ior=np.ones((n, k), F32), fresnel=np.zeros((n, k), np.int8),
                             f0=z3, f90=z3.copy(), exponent=np.zeros((n, k), F32), b=z3.copy(),
                             refl_tint=z3.copy(), trans_tint=z3.copy(), energy_scale=np.ones((n, k), F32),
                             ltc_a=np.zeros((n, k), F32), ltc_b=np.zeros((n, k), F32))


def _fields(obj):
    return [f.name for f in fields(obj)]


@dataclass
class Lobes:
    """The BSDF at a set of shading points, one row each.  Without the glossy stage only the diffuse
    weight is kept (the other fields are None)."""
    diffuse: np.ndarray                     # (N, 3) float32 Lambertian weight
    sw_diffuse: np.ndarray | None = None    # (N,) sample weight of the diffuse lobe
    mf: mf.MicrofacetLobe | None = None     # (N, K) microfacet lobes
    mf_weight: np.ndarray | None = None     # (N, K, 3) their closure weights
    sw_mf: np.ndarray | None = None         # (N, K) their sample weights
    # Where a Normal Map or Bump set the shading normal (with_detail; None: nowhere): the
    # interpolated normal and the microfacet lobes' normal in the local frame of the shading normal.
    detail: np.ndarray | None = None
    n_base: np.ndarray | None = None
    n_spec: np.ndarray | None = None

    @classmethod
    def zeros(cls, n: int, k: int = 0, glossy: bool = True) -> "Lobes":
        """n rows of no scattering at all, with k microfacet slots."""
        d = np.zeros((n, 3), F32)
        if not glossy:
            return cls(d)
        return cls(d, np.zeros(n, F32), _stack_zeros(n, k), np.zeros((n, k, 3), F32), np.zeros((n, k), F32))

    @classmethod
    def of_materials(cls, mt: MaterialTable, mat: np.ndarray, glossy: bool = True, cos_v=1.0) -> "Lobes":
        """The lobes of materials mat (constant inputs only: an expression counts as its
        default), seen at cosine cos_v to the normal from the front."""
        mat = np.asarray(mat)
        n = len(mat)
        lob = cls.zeros(n, mt.slots if glossy else 0, glossy)
        cos_v = np.broadcast_to(np.asarray(cos_v, np.float64), (n,))
        for m in np.unique(mat).tolist():
            rows = np.flatnonzero(mat == m)
            built = layering.Built(len(rows))
            for c in mt.closures[m]:
                if c.kind != "diffuse" and not glossy:
                    continue
                values = {k: cl.DEFAULTS[c.kind][k] if isinstance(c.param(k), Expr) else c.param(k)
                          for k in cl.DEFAULTS[c.kind]}
                layering.build(c, values, 1.0 if isinstance(c.weight, Expr) else c.weight, cos_v[rows],
                               np.zeros(len(rows), bool), built)
            built.into(lob, rows)
        return lob

    @property
    def slots(self) -> int:
        return 0 if self.mf is None else self.mf.kind.shape[1]

    def slot(self, k: int) -> mf.MicrofacetLobe:
        """Microfacet lobe k of every row (views)."""
        return mf.MicrofacetLobe(**{f: getattr(self.mf, f)[:, k] for f in _fields(self.mf)})

    def take(self, idx, lean: bool = False) -> "Lobes":
        """Rows idx; lean: the diffuse weight only."""
        if lean or self.mf is None:
            return Lobes(np.take(self.diffuse, idx, axis=0))
        return Lobes(*(None if v is None else (v.take(idx) if isinstance(v, mf.MicrofacetLobe) else np.take(v, idx, axis=0))
                       for v in (getattr(self, f) for f in _fields(self))))

    def put(self, idx, src: "Lobes"):
        """Rows idx = the rows of src (same slots)."""
        put_rows(self.diffuse, idx, src.diffuse)
        if self.mf is None or src.mf is None:
            return
        self.sw_diffuse[idx] = src.sw_diffuse
        for f in _fields(self.mf):
            getattr(self.mf, f)[idx] = getattr(src.mf, f)
        self.mf_weight[idx] = src.mf_weight
        self.sw_mf[idx] = src.sw_mf
        if src.detail is not None:
            n = len(self.diffuse)
            if self.detail is None:
                self.detail = np.zeros(n, bool)
                self.n_base, self.n_spec = np.zeros((n, 3), F32), np.zeros((n, 3), F32)
            self.detail[idx] = src.detail
            put_rows(self.n_base, idx, src.n_base)
            put_rows(self.n_spec, idx, src.n_spec)

    def with_detail(self, surf, t, b, n) -> "Lobes":
        """These lobes with the surface's perturbed normals (tracer.Surface ns_base, ns_spec) in the
        local frame (t, b, n) the shading frame built around its shading normal."""
        if surf.detail is None or self.mf is None:
            return self
        out = Lobes(self.diffuse, self.sw_diffuse, self.mf, self.mf_weight, self.sw_mf)
        out.detail = surf.detail
        out.n_base = to_local(surf.ns_base, t, b, n).astype(F32)
        out.n_spec = to_local(surf.ns_spec, t, b, n).astype(F32)
        return out

    # -- what the integrators ask of a point's lobes -----------------------------------------------
    def present(self):
        """(N, K) bool: the microfacet slots that hold a lobe."""
        return (self.mf.kind > 0) & (self.sw_mf > 0) if self.mf is not None else None

    def roughness_at_least(self, roughness: float) -> np.ndarray:
        """(N,) bool: every microfacet lobe there is at least this rough (Blender roughness)."""
        if self.mf is None:
            return np.ones(len(self.diffuse), bool)
        return ~np.any(self.present() & (self.mf.alpha < roughness ** 2), axis=1)

    def transmissive(self) -> np.ndarray:
        """(N,) bool: some lobe there refracts (glass, refraction)."""
        if self.mf is None:
            return np.zeros(len(self.diffuse), bool)
        return np.any(self.present() & ((self.mf.kind == mf.REFRACT) | (self.mf.kind == mf.GLASS)), axis=1)


# -- evaluation ---------------------------------------------------------------------------------
def diffuse_lobe(cos_i: np.ndarray) -> np.ndarray:
    """The Lambertian value without its weight: cos_i / pi above the surface (Cycles bsdf_diffuse)."""
    return np.where(cos_i > 0, cos_i * F32(s.INV_PI), 0).astype(F32)


def evaluate_diffuse(lobes: Lobes, cos_o: np.ndarray, cos_i: np.ndarray):
    """evaluate() of the diffuse lobe alone (no glossy material in the scene), from the cosines to
    the shading normal: no local frame needed."""
    lobe = diffuse_lobe(cos_i)
    return scale(lobes.diffuse, lobe).astype(F32), (s.cosine_hemisphere_pdf(cos_i) * (cos_i > 0)).astype(F32)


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
    return np.where(np.isfinite(out), out, 0).astype(F32)


def _lobe_frames(lobes: Lobes, n: int):
    """Per row: the microfacet lobes' normal and tangents in the shading frame (the identity where
    nothing tilted it)."""
    z = np.tile(np.array([0, 0, 1], F32), (n, 1))
    if lobes.detail is None:
        return None
    nrm = np.where(lobes.detail[:, None], lobes.n_spec, z)
    t, b = orthonormal_basis(nrm)
    return t, b, nrm


def _in_frame(v, frame):
    if frame is None:
        return v
    t, b, nrm = frame
    out = np.empty((len(v), 3), F32)
    for k, axis in enumerate((t, b, nrm)):
        out[:, k] = dot(v, axis)
    return out


def _from_frame(v, frame):
    if frame is None:
        return v
    t, b, nrm = frame
    return (v[:, :1] * t + v[:, 1:2] * b + v[:, 2:] * nrm).astype(F32)


def lobe_view_cosine(lobes: Lobes, wo: np.ndarray) -> np.ndarray:
    """(N,) the cosine of local wo to the microfacet lobes' normal (the shading normal, or the
    tilted one where detail)."""
    return _in_frame(wo, _lobe_frames(lobes, len(wo)))[:, 2]


def _total_sw(lobes: Lobes):
    return lobes.sw_diffuse.astype(np.float64) + lobes.sw_mf.astype(np.float64).sum(axis=1)


def evaluate(lobes: Lobes, wo: np.ndarray, wi: np.ndarray, glossy: bool = True):
    """BSDF value (N, 3: f times |cos|, Cycles' eval) and the mixture sampling pdf of wi (solid
    angle, N) for local wo, wi."""
    cos_i = wi[:, 2]
    if not glossy or lobes.mf is None:
        return evaluate_diffuse(lobes, wo[:, 2], cos_i)
    n = len(wo)
    lam = diffuse_lobe(cos_i)
    d = lobes.detail
    soft = None
    if d is not None:
        nb = lobes.n_base
        cos_bi = (nb * wi).sum(axis=1)
        soft = np.where(d, bump_shadowing(cos_bi, nb[:, 2]) * ~(cos_bi * nb[:, 2] * cos_i < 0), 1)
        lam = lam * soft
    value = scale(lobes.diffuse, lam).astype(np.float64)
    pdf = lobes.sw_diffuse.astype(np.float64) * s.cosine_hemisphere_pdf(cos_i) * (cos_i > 0)
    frame = _lobe_frames(lobes, n)
    v, l = _in_frame(wo, frame), _in_frame(wi, frame)
    for k in range(lobes.slots):
        sw = lobes.sw_mf[:, k]
        if not np.any((lobes.mf.kind[:, k] > 0) & (sw > 0)):
            continue
        lk = lobes.slot(k)
        val, p = mf.evaluate(lk, v, l)
        if d is not None:
            # Cycles rejects directions on the other side of the interpolated surface than the tilted normal says.
            ok = ~(cos_bi * (nb * frame[2]).sum(axis=1) * l[:, 2] < 0)
            val = val * np.where(d, ok, True)[:, None]
        sh = np.flatnonzero((lobes.mf.kind[:, k] == mf.SHEEN) & (sw > 0))
        if len(sh):
            # Sheen is a diffuse-type closure: around the shading normal, softened by a bump as the diffuse lobe.
            ps = sheen.evaluate(lk.ltc_a[sh], lk.ltc_b[sh], wo[sh], wi[sh])
            val[sh] = (ps * (1.0 if soft is None else soft[sh]))[:, None]
            p[sh] = ps
        value += lobes.mf_weight[:, k].astype(np.float64) * val
        pdf += sw * p
    total = _total_sw(lobes)
    with np.errstate(divide="ignore", invalid="ignore"):
        pdf = np.where(total > 0, pdf / np.where(total > 0, total, 1), 0)
    value = np.where(np.isfinite(value), value, 0)
    return value.astype(F32), np.where(np.isfinite(pdf), pdf, 0).astype(F32)


def sample(lobes: Lobes, wo: np.ndarray, u: np.ndarray, glossy: bool = True):
    """Sample wi from the lobe mixture (Cycles: pick a closure by sample weight, sample it, evaluate
    all of them unless the pick was singular).  u: (N, 3) uniforms (closure choice, 2D direction).

    Returns (wi local, value, pdf, delta, transmit, diffuse); the path weight is value / pdf; rows
    with pdf 0 are dead paths; delta: a singular lobe was taken (no MIS with light samples);
    diffuse: the diffuse or a sheen lobe was (Cycles' LABEL_DIFFUSE, for the caustics switches)."""
    n = len(wo)
    wi = s.cosine_hemisphere(u[:, 1], u[:, 2]).astype(F32)
    delta = np.zeros(n, bool)
    transmit = np.zeros(n, bool)
    if not glossy or lobes.mf is None:
        value, pdf = evaluate_diffuse(lobes, wo[:, 2], wi[:, 2])
        return wi, value, pdf, delta, transmit, np.ones(n, bool)
    total = _total_sw(lobes)
    cum = lobes.sw_diffuse.astype(np.float64)
    x = u[:, 0].astype(np.float64) * total
    pick = np.full(n, -1)
    lo = np.zeros(n)
    frame = _lobe_frames(lobes, n)
    v = _in_frame(wo, frame)
    sing_val = np.zeros((n, 3), F32)
    sing_pdf = np.zeros(n, F32)
    picked_sheen = np.zeros(n, bool)
    for k in range(lobes.slots):
        sw = lobes.sw_mf[:, k].astype(np.float64)
        here = (pick < 0) & (x >= cum) & (x < cum + sw) & (sw > 0)
        pick[here] = k
        lo[here] = cum[here]
        cum = cum + sw
        rows = np.flatnonzero(here)
        if len(rows) == 0:
            continue
        # The choice's leftover uniform picks reflection or refraction inside the lobe.
        u_left = ((x[rows] - lo[rows]) / sw[rows]).astype(F32)
        u3 = np.stack([u[rows, 1], u[rows, 2], np.clip(u_left, 0, np.float32(0.99999994))], axis=1)
        lk = lobes.slot(k).take(rows)
        l, val, p, singular, tr = mf.sample(lk, np.take(v, rows, axis=0), u3)
        wl = _from_frame(l, None if frame is None else tuple(np.take(a, rows, axis=0) for a in frame))
        sh = lk.kind == mf.SHEEN
        if sh.any():      # sampled around the shading normal (evaluate gives its value and pdf)
            ls, ps = sheen.sample(lk.ltc_a[sh], lk.ltc_b[sh], np.take(wo, rows[sh], axis=0), u3[sh, :2])
            wl[sh], p[sh], singular[sh], tr[sh] = ls, ps, False, False
            picked_sheen[rows[sh]] = True
        put_rows(wi, rows, wl)
        transmit[rows] = tr
        sr = rows[singular]
        delta[sr] = True
        sing_val[sr] = (lobes.mf_weight[sr, k] * val[singular]).astype(F32)
        sing_pdf[sr] = (p[singular] * sw[sr] / np.where(total[sr] > 0, total[sr], 1)).astype(F32)
        dead = rows[~(p > 0)]
        sing_pdf[dead] = 0
        delta[dead] = True          # nothing to evaluate: a dead path
    value, pdf = evaluate(lobes, wo, wi, True)
    value = np.where(delta[:, None], sing_val, value)
    pdf = np.where(delta, sing_pdf, pdf)
    below = (wi[:, 2] <= 0) & ~transmit
    if lobes.detail is not None:     # a tilted lobe may reflect below the diffuse normal
        below &= ~lobes.detail
    bad = ~(pdf > 0) | below | ~(total > 0)
    pdf = np.where(bad, 0, pdf).astype(F32)
    return wi, value.astype(F32), pdf, delta & ~bad, transmit, (pick < 0) | picked_sheen
