"""Light sources in Cycles' units, sampled for next-event estimation and hit by BSDF rays for MIS.

Unit conversions (Cycles 5.0 ``scene/light.cpp``, ``blender/light.cpp`` and ``kernel/light/*.h``),
with P = colour * energy * 2^exposure:

* point / spot, radius 0: intensity I = P / (4 pi) W/sr (irradiance I cos / d^2);
* point / spot, radius r > 0: a sphere of radiance L = P / (4 pi^2 r^2) (the same irradiance far away);
* spot: times smoothstep((cos a - cos(size/2)) / ((1 - cos(size/2)) * blend)); power is not
  renormalised into the cone;
* sun: irradiance E = strength W/m^2 from a disk of half-angle angle/2: L = E / (pi sin^2(angle/2));
* area: one-sided Lambertian L = P / (pi A), A = |u| |v| size_x size_y (x pi/4 for disk and ellipse),
  times Cycles' soft-box spread attenuation when spread < 180 degrees.  Square and rectangular
  lights of full spread are sampled by the solid angle they subtend (spherical rectangles, Urena
  et al. 2013, as Cycles' area_light_rect_sample); disks, ellipses and narrowed spreads uniformly
  by area;
* ``normalize = False``: the area-like factor is 1 instead of 1/area (Cycles 5.0).
* emissive triangles: radiance = Emission Color * Strength, two-sided; sampled by area x luminance.
* world: uniform radiance, sampled uniformly over the sphere.

Lights are chosen for NEE with probability half proportional to a power estimate, half uniform (a
sampling choice, not a bias).  Every pdf returned is in solid angle at the shading point and includes that choice.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import geometry as g
from . import sampling as s
from .geometry import luminance
from .scene import Light

DELTA_HALF_ANGLE = 1e-6  # a sun below this half-angle is a delta light (as Cycles treats angle 0)


def smoothstep01(x):
    x = np.clip(x, 0, 1)
    return x * x * (3 - 2 * x)


@dataclass
class LightSample:
    wi: np.ndarray        # (N, 3) float32 unit direction towards the light
    dist: np.ndarray      # (N,) float32 distance to the sampled point (inf for sun / world)
    Le: np.ndarray        # (N, 3) float32 radiance arriving along -wi (already attenuated)
    pdf: np.ndarray       # (N,) float32 solid-angle pdf incl. light choice; 0 = no sample
    delta: np.ndarray     # (N,) bool: no MIS possible (point lights, sharp sun)
    light: np.ndarray     # (N,) int32 chosen light entry (-1 none)
    tri: np.ndarray       # (N,) int32 emissive triangle sampled (-1: not a surface in the BVH)
    point: np.ndarray     # (N, 3) float32 sampled point on that triangle
    point_error: np.ndarray  # (N,) float32 its isotropic error bound (for the shadow ray's far-end offset)
    b1: np.ndarray | None = None   # (N,) float32 its barycentrics on that triangle
    b2: np.ndarray | None = None


class _AnalyticLight:
    """Precomputed frame and radiance of one Blender light."""

    def __init__(self, light: Light, scene_radius: float):
        m = light.matrix
        self.src = light
        self.type = light.type
        self.pos = m[:3, 3].astype(np.float64)
        ax_u = m[:3, 0].astype(np.float64)
        ax_v = m[:3, 1].astype(np.float64)
        ax_z = m[:3, 2].astype(np.float64)
        self.axis = -ax_z / max(np.linalg.norm(ax_z), 1e-30)   # emission direction (local -Z)
        P = np.array(light.strength, np.float64)
        self.visible_camera = bool(light.visible_camera)
        if self.type in ("POINT", "SPOT"):
            self.radius = max(float(light.radius), 0.0)
            if self.radius > 0:
                area = 4 * np.pi * self.radius ** 2
                self.radiance = P / (np.pi * (area if light.normalize else 1.0))
            else:
                self.intensity = P / (np.pi * (4.0 if light.normalize else 1.0))
            self.cos_half_spot = np.cos(0.5 * light.spot_size)
            self.spot_blend = float(light.spot_blend)
            self.power = luminance(P)
        elif self.type == "SUN":
            self.half = 0.5 * float(light.angle)
            self.cos_half = np.cos(self.half)
            if self.half > DELTA_HALF_ANGLE:
                area = np.pi * np.sin(self.half) ** 2
                self.radiance = P / (area if light.normalize else 1.0)
            else:
                self.irradiance = P
            self.power = luminance(P) * np.pi * scene_radius ** 2
        else:  # AREA
            ellipse = light.shape in ("DISK", "ELLIPSE")
            sy = light.size if light.shape in ("SQUARE", "DISK") else light.size_y
            self.ellipse = ellipse
            self.u = ax_u * light.size      # full extents along the light's local axes
            self.v = ax_v * sy
            self.n = -np.cross(ax_u, ax_v)
            nl = np.linalg.norm(self.n)
            self.n = self.n / nl if nl > 0 else self.axis
            self.area = np.linalg.norm(self.u) * np.linalg.norm(self.v) * (np.pi / 4 if ellipse else 1.0)
            norm = (1.0 / self.area) if (light.normalize and self.area > 0) else (1.0 if self.area > 0 else 0.0)
            self.radiance = P * norm / np.pi
            self.spread = float(light.spread)
            self.tan_half_spread = np.tan(0.5 * self.spread) if self.spread < np.pi - 1e-6 else np.inf
            self.spread_norm = _spread_normalisation(self.spread)
            self.power = luminance(P) if self.area > 0 else 0.0
            # Rectangles of full spread are sampled by solid angle (an orthonormal frame needed).
            self.len_u, self.len_v = float(np.linalg.norm(self.u)), float(np.linalg.norm(self.v))
            self.ax_u = self.u / self.len_u if self.len_u > 0 else ax_u
            self.ax_v = self.v / self.len_v if self.len_v > 0 else ax_v
            self.solid_angle_sampled = bool(not ellipse and not np.isfinite(self.tan_half_spread) and self.area > 0
                                            and abs(float(np.dot(self.ax_u, self.ax_v))) < 1e-6)

    # -- helpers ---------------------------------------------------------------------------
    def spot_mask(self, from_light: np.ndarray) -> np.ndarray:
        """Spot cone attenuation for unit directions from the light towards the lit points."""
        if self.type != "SPOT":
            return np.ones(len(from_light))
        cos_a = g.matvec(from_light, self.axis)
        c = self.cos_half_spot
        if self.spot_blend <= 0:
            return (cos_a > c).astype(np.float64)
        return smoothstep01((cos_a - c) / ((1 - c) * self.spot_blend))

    def spread_attenuation(self, cos_l: np.ndarray) -> np.ndarray:
        """Cycles' soft-box spread (kernel/light/area.h), normalised to keep the light's power."""
        if not np.isfinite(self.tan_half_spread):
            return np.ones_like(cos_l)
        sin_l = np.sqrt(np.maximum(0, 1 - cos_l * cos_l))
        with np.errstate(divide="ignore", invalid="ignore"):
            tan_l = np.where(cos_l > 0, sin_l / np.where(cos_l > 0, cos_l, 1), np.inf)
        return np.maximum(self.tan_half_spread - tan_l, 0) * self.spread_norm


# Below this solid angle (sr) a rectangle's is not resolved in float64: its pdf is taken from the
# planar (area) density instead, as Cycles does below 1e-5 in float32.
MIN_RECT_SOLID_ANGLE = 1e-9


def spherical_rectangle(p, centre, ax_u, len_u, ax_v, len_v, u1=None, u2=None):
    """Urena, Fajardo and King 2013, "An Area-Preserving Parametrization for Spherical Rectangles",
    in the cancellation-free form of Cycles' area_light_rect_sample (asin of the internal angles).

    p (N, 3) float64 shading points; the rectangle: centre, unit axes ax_u, ax_v, side lengths.
    Returns (points (N, 3) on the rectangle, or None without u1/u2; solid-angle pdf (N,)): uniform
    in the solid angle the rectangle subtends at p."""
    x, y = ax_u, ax_v
    z = np.cross(x, y)
    d = centre[None, :] - p
    z_signed = d @ z
    z0 = -np.abs(z_signed)             # in the frame whose z points away from the rectangle
    xc, yc = d @ x, d @ y
    x0, x1 = xc - 0.5 * len_u, xc + 0.5 * len_u
    y0, y1 = yc - 0.5 * len_v, yc + 0.5 * len_v
    zz = z0 * z0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # The normals of the four planes through p and an edge (columns, not an (N, 4) stack).
        nz = []
        for c in (-y0, x1, y1, -x0):
            v = c / np.sqrt(c * c + zz)
            nz.append(np.where(np.isfinite(v), v, 0.0))
        gs = [np.arcsin(np.clip(-nz[i] * nz[(i + 1) % 4], -1.0, 1.0)) for i in range(4)]
        S = -(gs[0] + gs[1] + gs[2] + gs[3])
        near_one = np.minimum(np.minimum(nz[0] * nz[0], nz[1] * nz[1]), np.minimum(nz[2] * nz[2], nz[3] * nz[3]))
        tiny = (S < MIN_RECT_SOLID_ANGLE) | (near_one > 1 - 1e-12)
        t2 = xc * xc + yc * yc + zz
        planar = -(t2 * np.sqrt(t2)) / (z0 * len_u * len_v)
        pdf = np.where(tiny, planar, 1.0 / np.where(S > 0, S, 1.0))
    pdf = np.where(np.isfinite(pdf) & (pdf > 0), pdf, 0.0)
    if u1 is None:
        return None, pdf
    b0, b1 = nz[0], nz[2]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        au = u1 * S + gs[2] + gs[3]
        sa = np.sin(au)
        fu = np.where(sa != 0, (np.cos(au) * b0 + b1) / np.where(sa != 0, sa, 1.0), 0.0)
        cu = np.clip(np.copysign(1.0 / np.sqrt(fu * fu + b0 * b0), fu), -1.0, 1.0)
        xu = np.clip(-(cu * z0) / np.maximum(np.sqrt(np.maximum(1.0 - cu * cu, 0.0)), 1e-12), x0, x1)
        d2 = xu * xu + zz
        h0 = y0 / np.sqrt(d2 + y0 * y0)
        h1 = y1 / np.sqrt(d2 + y1 * y1)
        hv = h0 + u2 * (h1 - h0)
        hv2 = hv * hv
        yv = np.where(hv2 < 1.0 - 1e-12, hv * np.sqrt(d2 / np.maximum(1.0 - hv2, 1e-300)), y1)
    # Tiny rectangles: their solid angle is not resolved, sample them by area (the pdf above is planar).
    xu = np.where(tiny, xc + (u1 - 0.5) * len_u, xu)
    yv = np.where(tiny, yc + (u2 - 0.5) * len_v, yv)
    # z0 times the flipped axis is the signed distance times z: the rectangle's plane.
    q = p + xu[:, None] * x[None, :] + yv[:, None] * y[None, :] + z_signed[:, None] * z[None, :]
    q = np.where(np.isfinite(q), q, centre[None, :])
    return q, pdf


def _spread_normalisation(spread: float) -> float:
    """k such that k * max(tan(h) - tan(theta), 0) has the cosine-weighted integral of a Lambertian (pi)."""
    if spread >= np.pi - 1e-6:
        return 1.0
    h = 0.5 * spread
    if h <= 0:
        return 0.0
    integral = 2 * np.pi * (np.tan(h) * np.sin(h) ** 2 / 2 - (h / 2 - np.sin(2 * h) / 4))
    return np.pi / integral if integral > 0 else 0.0


def _pick(cdf: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Index of the first cdf entry above u (searchsorted 'right', clamped to the last entry); a few
    comparisons for a short cdf instead of a binary search per row."""
    if len(cdf) > 8:
        return np.minimum(np.searchsorted(cdf, u, side="right"), len(cdf) - 1)
    k = np.zeros(len(u), np.int64)
    for c in cdf[:-1]:
        k += u >= c
    return k


class LightSet:
    """Everything that emits: analytic lights, emissive triangles, the world.

    ``use_lights`` / ``use_emitters`` / ``use_world`` come from the effects plan; an unused group is
    simply absent, and with every group absent NEE returns empty samples.
    """

    def __init__(self, lights, geom, materials_table, world_color, scene_radius: float,
                 use_lights=True, use_emitters=True, use_world=True, emission_at=None):
        """emission_at(tri, b1, b2) -> (N, 3): the emitted radiance at points of flat triangles
        (shading.emission), for emitters whose Emission is textured; None: the table's constants."""
        self.emission_at = emission_at
        self.analytic = [_AnalyticLight(l, scene_radius) for l in lights] if use_lights else []
        self.analytic = [l for l in self.analytic if l.power > 0]
        self.geom = geom
        self.mt = materials_table
        self.world = np.asarray(world_color, np.float32) if use_world and max(world_color) > 0 else None
        weights = [l.power for l in self.analytic]
        # Emissive triangles, chosen within the group by area x luminance (degenerate ones are
        # already gone from the flat geometry, so no area is zero here).
        self.emitter_tris = np.zeros(0, np.int64)
        self.emitter_group = -1
        if use_emitters and geom.count:
            em_lum = luminance(materials_table.emission[geom.material].astype(np.float64))
            textured = self._textured_emitters(geom, materials_table)
            if len(textured):
                # Textured emission: chosen by its mean over four points of each triangle (any
                # choice weight is unbiased; one that is 0 leaves that triangle to BSDF rays).
                em_lum[textured] = self._mean_luminance(textured)
            w = geom.area * em_lum
            tri = np.flatnonzero(w > 0)
            if len(tri):
                self.emitter_tris = tri
                pm = w[tri] / w[tri].sum()
                self.emitter_cdf = np.cumsum(pm)
                self.emitter_cdf[-1] = 1.0
                self.emitter_pmf_full = np.zeros(geom.count)
                self.emitter_pmf_full[tri] = pm
                self.emitter_group = len(weights)
                weights.append(np.pi * w[tri].sum())
        self.world_entry = -1
        if self.world is not None:
            self.world_entry = len(weights)
            weights.append(luminance(self.world.astype(np.float64)) * 4 * np.pi ** 2 * scene_radius ** 2)
        weights = np.array(weights, np.float64)
        self.count = len(weights)
        if self.count:
            weights = np.where(np.isfinite(weights) & (weights > 0), weights, 0)
            if weights.sum() <= 0:
                weights = np.ones(self.count)
            # Defensive mixture: half by power, half uniform, so a dim light near the shading point is
            # not starved by a strong one far away (power alone knows nothing of distance).
            self.pmf = 0.5 * weights / weights.sum() + 0.5 / self.count
            self.cdf = np.cumsum(self.pmf)
            self.cdf[-1] = 1.0
        else:
            self.pmf = np.zeros(0)
        self._spheres = self._area_emitter_spheres()

    def _textured_emitters(self, geom, mt) -> np.ndarray:
        """Triangles whose material's emission is an expression (textured)."""
        if self.emission_at is None:
            return np.zeros(0, np.int64)
        mats = [m for m, inputs in mt.textured.items() if "emission" in inputs]
        return np.flatnonzero(np.isin(geom.material, mats)) if mats else np.zeros(0, np.int64)

    def _mean_luminance(self, tri: np.ndarray) -> np.ndarray:
        points = ((1 / 3, 1 / 3), (1 / 6, 1 / 6), (2 / 3, 1 / 6), (1 / 6, 2 / 3))
        total = np.zeros(len(tri))
        for b1, b2 in points:
            le = self.emission_at(tri, np.full(len(tri), b1, np.float32), np.full(len(tri), b2, np.float32))
            total += luminance(np.asarray(le, np.float64))
        out = total / len(points)
        return np.where(np.isfinite(out) & (out > 0), out, 0.0)

    @property
    def empty(self) -> bool:
        return self.count == 0

    # Area-sampled emitters (emissive triangles, area lamps) as bounding spheres, for near_area_emitter.
    MAX_NEAR_TESTS = 64
    NEAR_FACTOR = 4.0

    def _area_emitter_spheres(self):
        """(centres, radii), or None when there are more than MAX_NEAR_TESTS."""
        # Rectangles sampled by solid angle are not among them: their sample weight Le f cos / pdf is
        # bounded by Le f times the solid angle however close the point.
        areas = [L for L in self.analytic if L.type == "AREA" and not L.solid_angle_sampled]
        if len(self.emitter_tris) + len(areas) > self.MAX_NEAR_TESTS:
            return None
        c, r = [], []
        if len(self.emitter_tris):
            t = self.emitter_tris
            v = np.stack([self.geom.v0[t], self.geom.v1[t], self.geom.v2[t]], axis=1).astype(np.float64)
            cen = v.mean(axis=1)
            c.append(cen)
            r.append(np.sqrt(((v - cen[:, None, :]) ** 2).sum(axis=2)).max(axis=1))
        if areas:
            c.append(np.array([L.pos for L in areas]))
            r.append(np.array([0.5 * np.hypot(np.linalg.norm(L.u), np.linalg.norm(L.v)) for L in areas]))
        return (np.concatenate(c), np.concatenate(r)) if c else (np.zeros((0, 3)), np.zeros(0))

    def near_area_emitter(self, p: np.ndarray) -> np.ndarray:
        """(N,) bool: p lies within NEAR_FACTOR radii of an area-sampled emitter (or there are too many
        to test).  Farther away, the light sample's value f Le cos_i cos_l A / d^2 varies by a bounded
        factor over the emitter; closer, it does not (the emitter seen at grazing angles, from close
        by), and only MIS with a BSDF ray keeps such points from turning into fireflies."""
        if self._spheres is None:
            return np.ones(len(p), bool)
        cen, rad = self._spheres
        near = np.zeros(len(p), bool)
        pd = p.astype(np.float64)
        for c, r in zip(cen, rad):
            d = pd - c
            near |= g.dot(d, d) < (self.NEAR_FACTOR * r) ** 2
        return near

    # -- next-event estimation ---------------------------------------------------------------
    def sample(self, p: np.ndarray, u: np.ndarray) -> LightSample:
        """One light sample per shading point p (N, 3); u: (N, 3) uniforms."""
        n = len(p)
        wi = np.zeros((n, 3), np.float32)
        wi[:, 2] = 1
        dist = np.zeros(n, np.float32)
        Le = np.zeros((n, 3), np.float32)
        pdf = np.zeros(n, np.float32)
        delta = np.zeros(n, bool)
        choice = np.full(n, -1, np.int32)
        tri = np.full(n, -1, np.int32)
        point = np.zeros((n, 3), np.float32)
        perr = np.zeros(n, np.float32)
        bary1, bary2 = np.zeros(n, np.float32), np.zeros(n, np.float32)
        if self.empty or n == 0:
            return LightSample(wi, dist, Le, pdf, delta, choice, tri, point, perr, bary1, bary2)
        # Choose the entry, then rescale u[:, 0] so it can be reused within the entry.
        k = _pick(self.cdf, u[:, 0])
        lo = np.where(k > 0, self.cdf[np.maximum(k - 1, 0)], 0.0)
        u0 = np.clip((u[:, 0] - lo) / np.maximum(self.pmf[k], 1e-300), 0, 1 - 1e-7).astype(np.float32)
        choice[:] = k
        for e in np.flatnonzero(np.bincount(k, minlength=self.count)):   # the entries chosen (no sort)
            idx = np.flatnonzero(k == e)
            if e == self.emitter_group:
                p_i = np.take(p, idx, axis=0)
                r, (t_i, q_i, qe_i, b1_i, b2_i) = self._sample_emitters(p_i, u0[idx], u[idx, 1], u[idx, 2])
                tri[idx], perr[idx], bary1[idx], bary2[idx] = t_i, qe_i, b1_i, b2_i
                g.put_rows(point, idx, q_i)
            elif e == self.world_entry:
                r = self._sample_world(u[idx, 1], u[idx, 2])
            else:
                L = self.analytic[e]
                p_i = None if L.type == "SUN" else np.take(p, idx, axis=0).astype(np.float64)
                r = self._sample_analytic(L, p_i, u[idx, 1], u[idx, 2])
            w_i, d_i, L_i, pdf_i, delta_i = r
            g.put_rows(wi, idx, w_i)
            dist[idx] = d_i
            g.put_rows(Le, idx, np.broadcast_to(L_i, (len(idx), 3)))
            pdf[idx] = pdf_i * self.pmf[e]
            delta[idx] = delta_i
        # A non-finite component anywhere in a row makes the row's sum non-finite: one pass each.
        bad = ~np.isfinite(pdf) | ~np.isfinite(Le[:, 0] + Le[:, 1] + Le[:, 2]) | ~np.isfinite(wi[:, 0] + wi[:, 1] + wi[:, 2])
        pdf[bad] = 0
        Le[bad] = 0
        return LightSample(wi, dist, Le, pdf, delta, choice, tri, point, perr, bary1, bary2)

    def _sample_world(self, u1, u2):
        n = len(u1)
        wi = s.uniform_sphere(u1, u2).astype(np.float32)
        return (wi, np.full(n, np.inf, np.float32), np.broadcast_to(self.world, (n, 3)),
                np.full(n, 1 / (4 * np.pi), np.float32), np.zeros(n, bool))

    def _sample_emitters(self, p, u0, u1, u2):
        """p: (N, 3) float32 shading points.  The connection is float32 (the difference of two float32
        points is correctly rounded), its pdf float64."""
        n = len(p)
        j = _pick(self.emitter_cdf, u0)
        tri = self.emitter_tris[j]
        b1, b2 = s.uniform_triangle(u1, u2)
        geo = self.geom
        b0 = (np.float32(1) - b1 - b2).astype(np.float32)
        p0, p1, p2 = (np.take(v, tri, axis=0) for v in (geo.v0, geo.v1, geo.v2))
        q32 = g.lincomb(b0, p0, b1, p1, b2, p2).astype(np.float32, copy=False)
        q_err = g.point_error_bound(b0, b1, b2, p0, p1, p2).astype(np.float32)
        one = np.float32(1)
        d = q32 - np.asarray(p, np.float32)
        d2 = g.dot(d, d)
        dl = np.sqrt(d2)
        wi = g.scale(d, one / np.where(dl > 0, dl, one))
        cos_l = np.abs(g.dot(wi, np.take(geo.ng, tri, axis=0)))
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            pdf = self.emitter_pmf_full[tri] * d2.astype(np.float64) / (geo.area[tri] * cos_l.astype(np.float64))
        ok = (dl > 0) & (cos_l > 1e-7) & np.isfinite(pdf)
        if self.emission_at is not None:
            Le = g.scale(np.asarray(self.emission_at(tri, b1.astype(np.float32), b2.astype(np.float32)), np.float32), ok)
        else:
            Le = g.scale(np.take(self.mt.emission, np.take(geo.material, tri), axis=0), ok)
        return ((wi, dl, Le, np.where(ok, pdf, 0), np.zeros(n, bool)), (tri.astype(np.int32), q32, q_err, b1, b2))

    def _sample_analytic(self, L: _AnalyticLight, p, u1, u2):
        """p: (N, 3) float64 shading points (None for a sun, which does not need them)."""
        n = len(u1)
        if L.type == "SUN":
            if L.half > DELTA_HALF_ANGLE:
                # One frame for the constant sun axis (not one per row).
                local = s.uniform_cone(u1, u2, np.float32(L.cos_half))
                ax = -L.axis[None, :]
                t, b = g.orthonormal_basis(ax)
                wi = g.matmul3(local.astype(np.float32), np.concatenate([t, b, ax]).astype(np.float32))
                pdf = np.full(n, s.uniform_cone_pdf(np.array(L.cos_half)))
                Le = np.broadcast_to(L.radiance, (n, 3))
                return wi.astype(np.float32), np.full(n, np.inf, np.float32), Le, pdf, np.zeros(n, bool)
            wi = np.broadcast_to(-L.axis, (n, 3)).astype(np.float32)
            return (wi, np.full(n, np.inf, np.float32), np.broadcast_to(L.irradiance, (n, 3)),
                    np.ones(n), np.ones(n, bool))
        if L.type in ("POINT", "SPOT"):
            d = L.pos - p
            d2 = g.dot(d, d)
            dl = np.sqrt(d2)
            to_light = d / np.where(dl > 0, dl, 1)[:, None]
            mask = L.spot_mask(-to_light)
            if L.radius <= 0:
                with np.errstate(divide="ignore", invalid="ignore"):
                    Le = L.intensity[None, :] * (mask / d2)[:, None]
                ok = dl > 0
                return (to_light.astype(np.float32), dl.astype(np.float32), np.where(ok[:, None], Le, 0),
                        ok.astype(np.float64), np.ones(n, bool))
            # Sphere: sample the cone it subtends; shading points inside the sphere get nothing.
            sin2 = np.minimum(L.radius ** 2 / np.maximum(d2, 1e-300), 1.0)
            cos_max = np.sqrt(np.maximum(0, 1 - sin2))
            outside = d2 > L.radius ** 2 * (1 + 1e-6)
            local = s.uniform_cone(u1.astype(np.float64), u2.astype(np.float64), cos_max)
            t, b = g.orthonormal_basis(to_light)
            wi = g.to_world(local, t, b, to_light)
            # Distance to the sphere along wi (near root).
            bq = g.dot(wi, d)
            disc = np.maximum(bq * bq - (d2 - L.radius ** 2), 0)
            tnear = bq - np.sqrt(disc)
            pdf = s.uniform_cone_pdf(cos_max)
            ok = outside & (pdf > 0) & np.isfinite(pdf)
            Le = L.radiance[None, :] * (mask * ok)[:, None]
            return wi.astype(np.float32), tnear.astype(np.float32), Le, np.where(ok, pdf, 0), np.zeros(n, bool)
        if L.solid_angle_sampled:
            q, pdf = spherical_rectangle(p, L.pos, L.ax_u, L.len_u, L.ax_v, L.len_v,
                                         u1.astype(np.float64), u2.astype(np.float64))
            d = q - p
            d2 = g.dot(d, d)
            dl = np.sqrt(d2)
            wi = d / np.where(dl > 0, dl, 1)[:, None]
            cos_l = -g.matvec(wi, L.n)                 # > 0 when p is in front of the light
        else:
            # Uniform over the ellipse / the rectangle.
            if L.ellipse:
                x, y = s.concentric_disk(u1.astype(np.float64), u2.astype(np.float64))
                x, y = 0.5 * x, 0.5 * y
            else:
                x, y = u1.astype(np.float64) - 0.5, u2.astype(np.float64) - 0.5
            q = L.pos + x[:, None] * L.u + y[:, None] * L.v
            d = q - p
            d2 = g.dot(d, d)
            dl = np.sqrt(d2)
            wi = d / np.where(dl > 0, dl, 1)[:, None]
            cos_l = -g.matvec(wi, L.n)
            with np.errstate(divide="ignore", invalid="ignore"):
                pdf = d2 / (L.area * cos_l)
        ok = (cos_l > 1e-7) & (dl > 0) & np.isfinite(pdf)
        att = L.spread_attenuation(np.where(ok, cos_l, 1.0))
        Le = L.radiance[None, :] * (att * ok)[:, None]
        return wi.astype(np.float32), dl.astype(np.float32), Le, np.where(ok, pdf, 0), np.zeros(n, bool)

    # -- lights hit by BSDF-sampled (or camera) rays -------------------------------------------
    def emitted_analytic(self, o: np.ndarray, d: np.ndarray, t_hit: np.ndarray, camera: bool, t_min=None,
                         where: bool = False):
        """Radiance of analytic lights crossed before t_hit (and after t_min, for the part of a ray
        beyond a transparent surface), with each light's NEE pdf from o for MIS.

        Returns a list of (rows, Le (k, 3), light_pdf (k,)); where: (rows, Le, light_pdf, light
        entry, distance along the ray (inf for the sun)).  Camera rays see only lights whose object
        has Ray Visibility > Camera on (off by default in Blender).
        """
        after = 0.0 if t_min is None else t_min
        out = []
        o64 = o.astype(np.float64)
        d64 = d.astype(np.float64)
        for e, L in enumerate(self.analytic):
            if camera and not L.visible_camera:
                continue
            if L.type in ("POINT", "SPOT") and L.radius > 0:
                oc = o64 - L.pos
                b = g.dot(oc, d64)
                c = g.dot(oc, oc) - L.radius ** 2
                disc = b * b - c
                hit = (disc > 0) & (c > 0)
                t = -b - np.sqrt(np.maximum(disc, 0))
                hit &= (t > after) & (t < t_hit)
                rows = np.flatnonzero(hit)
                if len(rows) == 0:
                    continue
                d2 = c[rows] + L.radius ** 2
                cos_max = np.sqrt(np.maximum(0, 1 - L.radius ** 2 / d2))
                to_l = -oc[rows] / np.sqrt(d2)[:, None]
                Le = L.radiance[None, :] * L.spot_mask(-to_l)[:, None]
                out.append((rows, Le, s.uniform_cone_pdf(cos_max) * self.pmf[e]) + ((e, t[rows]) if where else ()))
            elif L.type == "AREA":
                den = g.matvec(d64, L.n)
                with np.errstate(divide="ignore", invalid="ignore"):
                    t = g.matvec(L.pos - o64, L.n) / den
                front = den < 0
                hit = front & (t > after) & (t < t_hit) & np.isfinite(t)
                rows = np.flatnonzero(hit)
                if len(rows) == 0:
                    continue
                q = o64[rows] + t[rows, None] * d64[rows] - L.pos
                uu = L.u / np.dot(L.u, L.u)
                vv = L.v / np.dot(L.v, L.v)
                x = g.matvec(q, uu)
                y = g.matvec(q, vv)
                inside = (x * x + y * y <= 0.25) if L.ellipse else ((np.abs(x) <= 0.5) & (np.abs(y) <= 0.5))
                rows = rows[inside]
                if len(rows) == 0:
                    continue
                cos_l = -den[rows]
                tt = t[rows]
                Le = L.radiance[None, :] * L.spread_attenuation(cos_l)[:, None]
                if L.solid_angle_sampled:
                    pdf = spherical_rectangle(o64[rows], L.pos, L.ax_u, L.len_u, L.ax_v, L.len_v)[1]
                else:
                    pdf = tt * tt / (L.area * cos_l)
                out.append((rows, Le, pdf * self.pmf[e]) + ((e, tt) if where else ()))
            elif L.type == "SUN" and L.half > DELTA_HALF_ANGLE:
                rows = np.flatnonzero(~np.isfinite(t_hit) & (g.matvec(d64, -L.axis) >= L.cos_half))
                if len(rows) == 0:
                    continue
                Le = np.broadcast_to(L.radiance, (len(rows), 3))
                out.append((rows, Le, np.full(len(rows), s.uniform_cone_pdf(np.array(L.cos_half)) * self.pmf[e]))
                           + ((e, np.full(len(rows), np.inf)) if where else ()))
        return out

    def emitter_pdf(self, tri: np.ndarray, p_from: np.ndarray, p_hit: np.ndarray, ng_hit: np.ndarray):
        """NEE pdf (solid angle, incl. choice) of reaching emissive triangle tri at p_hit from p_from."""
        if self.emitter_group < 0:
            return np.zeros(len(tri))
        d = p_hit.astype(np.float64) - p_from.astype(np.float64)
        d2 = g.dot(d, d)
        cos_l = np.abs(g.dot(d, ng_hit)) / np.sqrt(np.maximum(d2, 1e-300))
        with np.errstate(divide="ignore", invalid="ignore"):
            pdf = self.pmf[self.emitter_group] * self.emitter_pmf_full[tri] * d2 / (self.geom.area[tri] * cos_l)
        return np.where(np.isfinite(pdf), pdf, 0)

    def world_pdf(self) -> float:
        return self.pmf[self.world_entry] / (4 * np.pi) if self.world_entry >= 0 else 0.0
