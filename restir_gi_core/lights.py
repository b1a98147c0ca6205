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

Choosing a light for NEE (a sampling choice, not a bias): first among 'local' lights (all with a
position), each sun and the world, half by a power estimate and half uniformly; then among the local
ones by a light tree's importance at the shading point (light_tree.py), as Cycles does.  Every pdf
returned is in solid angle at the shading point and includes that choice (selection_pmf).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import geometry as g
from . import sampling as s
from .geometry import luminance
from .light_tree import FlatSelection, LightTree
from .scene import Light
from .tracer import RAY_TMAX, _build_scene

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

    p (N, 3) float64 shading points; the rectangle: centre, unit axes ax_u, ax_v, side lengths, one
    for all points or one per point ((N, 3) and (N,) arrays).
    Returns (points (N, 3) on the rectangle, or None without u1/u2; solid-angle pdf (N,)): uniform
    in the solid angle the rectangle subtends at p."""
    z = np.cross(ax_u, ax_v)
    x, y, z = (np.broadcast_to(a, p.shape) for a in (ax_u, ax_v, z))
    d = centre - p
    z_signed = g.dot(d, z)
    z0 = -np.abs(z_signed)             # in the frame whose z points away from the rectangle
    xc, yc = g.dot(d, x), g.dot(d, y)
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
    q = p + xu[:, None] * x + yv[:, None] * y + z_signed[:, None] * z
    q = np.where(np.isfinite(q), q, np.broadcast_to(centre, q.shape))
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


def receiver_normals(ns: np.ndarray, refracts: np.ndarray) -> np.ndarray:
    """The normals the light tree weighs a receiver's lights by: the shading normal, or zero (no
    normal) where the surface refracts and light arrives from both sides."""
    return np.where(np.asarray(refracts)[:, None], np.float32(0), np.asarray(ns, np.float32))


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
                 use_lights=True, use_emitters=True, use_world=True, emission_at=None, light_tree=True):
        """emission_at(tri, b1, b2) -> (N, 3): the emitted radiance at points of flat triangles
        (shading.emission), for emitters whose Emission is textured; None: the table's constants.
        light_tree: choose among local lights by a light tree (else by a constant pmf, FlatSelection)."""
        self.use_tree = light_tree
        self.emission_at = emission_at
        self.analytic = [_AnalyticLight(l, scene_radius) for l in lights] if use_lights else []
        for i, L in enumerate(self.analytic):
            L.source = i                 # its index in `lights` (entries skip the lights that are off)
        self.analytic = [l for l in self.analytic if l.power > 0]
        self.geom = geom
        self.mt = materials_table
        self.world = np.asarray(world_color, np.float32) if use_world and max(world_color) > 0 else None
        # Emissive triangles, weighted by area x luminance (degenerate ones are already gone from
        # the flat geometry, so no area is zero here).
        self.emitter_tris = np.zeros(0, np.int64)
        self.emitter_group = len(self.analytic)      # the entry of every emissive triangle
        emitter_energy = np.zeros(0)
        if use_emitters and geom.count:
            em_lum = luminance(materials_table.emission[geom.material].astype(np.float64))
            textured = self._textured_emitters(geom, materials_table)
            if len(textured):
                # Textured emission: weighted by its mean over four points of each triangle (any
                # weight is unbiased; one that is 0 leaves that triangle to BSDF rays).
                em_lum[textured] = self._mean_luminance(textured)
            w = geom.area * em_lum
            tri = np.flatnonzero(np.isfinite(w) & (w > 0))
            self.emitter_tris = tri
            emitter_energy = np.pi * w[tri]
        if not len(self.emitter_tris):
            self.emitter_group = -1
        self.world_entry = -1
        if self.world is not None:
            self.world_entry = len(self.analytic) + 1
        self._build_selection(emitter_energy, scene_radius)
        self._build_rectangles()
        # The lights whose emitted radiance depends on the direction (spot_mask, spread_attenuation):
        # spots and area lights of narrowed spread.
        self.shaped_entries = [e for e, L in enumerate(self.analytic)
                               if L.type == "SPOT" or (L.type == "AREA" and np.isfinite(L.tan_half_spread))]
        self._spheres = self._area_emitter_spheres()

    # -- choosing a light ------------------------------------------------------------------------
    def _build_selection(self, emitter_energy, scene_radius):
        """Two levels: a top choice among 'local' (every light with a position: point, spot, area
        lights and emissive triangles, in one light tree), each sun and the world, half by power and
        half uniform; then, for local, the light tree's choice at the shading point."""
        local = [e for e, L in enumerate(self.analytic) if L.type != "SUN"]
        n_tri = len(self.emitter_tris)
        self.tree = None
        self.leaf_entry = np.zeros(0, np.int64)     # tree emitter -> entry (analytic index or emitter_group)
        self.tree_index_of_entry = np.full(len(self.analytic), -1, np.int64)
        self.tree_index_of_tri = np.full(self.geom.count if n_tri else 0, -1, np.int64)
        top_weights, self.top_entry = [], []        # top_entry: -2 local, else an entry
        if local or n_tri:
            lo, hi, energy, axis, t_o, t_e = self._tree_emitters(local, emitter_energy)
            self.tree = LightTree(lo, hi, energy, axis, t_o, t_e) if self.use_tree else \
                FlatSelection(energy, np.r_[np.full(len(local), -1), np.zeros(n_tri, np.int64)])
            self.leaf_entry = np.array(local + [self.emitter_group] * n_tri, np.int64)
            self.tree_index_of_entry[local] = np.arange(len(local))
            if n_tri:
                self.tree_index_of_tri[self.emitter_tris] = len(local) + np.arange(n_tri)
            top_weights.append(energy.sum())
            self.top_entry.append(-2)
        for e, L in enumerate(self.analytic):
            if L.type == "SUN":
                top_weights.append(L.power)
                self.top_entry.append(e)
        if self.world is not None:
            top_weights.append(luminance(self.world.astype(np.float64)) * 4 * np.pi ** 2 * scene_radius ** 2)
            self.top_entry.append(self.world_entry)
        weights = np.array(top_weights, np.float64)
        self.count = len(weights)
        self.top_pmf = np.zeros(0)
        self.local_pmf = 0.0
        if self.count:
            weights = np.where(np.isfinite(weights) & (weights > 0), weights, 0)
            if weights.sum() <= 0:
                weights = np.ones(self.count)
            # Defensive mixture: half by power, half uniform, so a dim sun is not starved by a
            # strong lamp (power alone knows nothing of distance; the tree does, within local).
            self.top_pmf = 0.5 * weights / weights.sum() + 0.5 / self.count
            self.top_cdf = np.cumsum(self.top_pmf)
            self.top_cdf[-1] = 1.0
            if self.tree is not None:
                self.local_pmf = float(self.top_pmf[0])
        self.entry_top_pmf = {e: float(pm) for e, pm in zip(self.top_entry, self.top_pmf) if e != -2}

    def _build_rectangles(self):
        """Rectangles sampled by solid angle, as arrays: NEE and BSDF-ray hits handle all of them in
        one vectorized pass (rather than one pass per light, which costs more than the maths when
        a scene has dozens of small lamps)."""
        ent = [e for e, L in enumerate(self.analytic) if L.type == "AREA" and L.solid_angle_sampled]
        self.rect_entry = np.array(ent, np.int64)
        self.rect_slot = np.full(len(self.analytic) + 2, -1, np.int64)   # entry -> slot (-1: not one)
        self.rect_slot[self.rect_entry] = np.arange(len(ent))
        Ls = [self.analytic[e] for e in ent]
        col = lambda f: np.array([np.ravel(f(L)) for L in Ls], np.float64).reshape(len(Ls), 3)  # noqa: E731
        self.rect_pos, self.rect_n = col(lambda L: L.pos), col(lambda L: L.n)
        self.rect_ax_u, self.rect_ax_v = col(lambda L: L.ax_u), col(lambda L: L.ax_v)
        self.rect_len_u = np.array([L.len_u for L in Ls], np.float64)
        self.rect_len_v = np.array([L.len_v for L in Ls], np.float64)
        self.rect_radiance = col(lambda L: L.radiance)
        self.rect_camera = np.array([L.visible_camera for L in Ls], bool)
        self._rect_scene = None

    def _rect_choice_pmf(self, p, slot, nrm=None):
        """(N,) selection pmf of rectangles of slots slot (N,) at points p (N, 3), normals nrm."""
        entry = self.rect_entry[slot]
        if self.tree is not None and self.local_pmf > 0:
            return self.local_pmf * self.tree.pmf(p, self.tree_index_of_entry[entry], nrm)
        return np.zeros(len(p))

    def _tree_emitters(self, local, emitter_energy):
        """Bounding boxes, energies and orientation cones of the local lights then the emissive
        triangles (light_tree.LightTree's inputs)."""
        lo, hi, energy, axis, t_o, t_e = [], [], [], [], [], []
        for e in local:
            L = self.analytic[e]
            if L.type == "AREA":
                corners = L.pos + np.array([su * 0.5 * L.u + sv * 0.5 * L.v for su in (-1, 1) for sv in (-1, 1)])
                lo.append(corners.min(axis=0))
                hi.append(corners.max(axis=0))
                axis.append(L.n)
                t_o.append(0.0)
                t_e.append(min(np.pi / 2, 0.5 * L.spread))
            else:
                lo.append(L.pos - L.radius)
                hi.append(L.pos + L.radius)
                if L.type == "SPOT":
                    axis.append(L.axis)
                    t_o.append(0.0)
                    t_e.append(min(np.pi, np.arccos(np.clip(L.cos_half_spot, -1, 1))))
                else:
                    axis.append(np.array([0.0, 0.0, 1.0]))
                    t_o.append(np.pi)
                    t_e.append(np.pi / 2)
            energy.append(L.power)
        lo = np.array(lo, np.float64).reshape(-1, 3)
        hi = np.array(hi, np.float64).reshape(-1, 3)
        axis = np.array(axis, np.float64).reshape(-1, 3)
        t = self.emitter_tris
        if len(t):
            v = np.stack([self.geom.v0[t], self.geom.v1[t], self.geom.v2[t]], axis=1).astype(np.float64)
            lo = np.concatenate([lo, v.min(axis=1)])
            hi = np.concatenate([hi, v.max(axis=1)])
            # Two-sided: an axis in the triangle's plane with theta_o = pi/2 holds both normals (Cycles).
            edge = v[:, 0] - v[:, 1]
            en = np.linalg.norm(edge, axis=1)
            axis = np.concatenate([axis, edge / np.where(en > 0, en, 1)[:, None]])
            t_o += [np.pi / 2] * len(t)
            t_e += [np.pi / 2] * len(t)
            energy = np.concatenate([np.array(energy, np.float64), emitter_energy])
        return lo, hi, np.asarray(energy, np.float64), axis, np.array(t_o), np.array(t_e)

    def selection_pmf(self, p: np.ndarray, entry: int, tri: np.ndarray | None = None, nrm=None) -> np.ndarray:
        """(N,) probability that NEE at points p (N, 3) with receiver normals nrm (see sample) picks
        light entry (and, for the emissive triangles' entry, triangle tri (N,)): the pmf the light
        sample's pdf includes."""
        n = len(p)
        if entry in self.entry_top_pmf:
            return np.full(n, self.entry_top_pmf[entry])
        if self.tree is None:
            return np.zeros(n)
        if entry == self.emitter_group and entry >= 0:
            k = np.take(self.tree_index_of_tri, np.asarray(tri, np.int64))
            pm = self.tree.pmf(p, np.maximum(k, 0), nrm)
            return self.local_pmf * np.where(k >= 0, pm, 0.0)
        k = self.tree_index_of_entry[entry] if 0 <= entry < len(self.analytic) else -1
        if k < 0:
            return np.zeros(n)
        return self.local_pmf * self.tree.pmf(p, np.full(n, k), nrm)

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
    def sample(self, p: np.ndarray, u: np.ndarray, nrm=None) -> LightSample:
        """One light sample per shading point p (N, 3); u: (N, 3) uniforms.  nrm: the receivers'
        normals for the light tree (receiver_normals; None: positions only).  Every MIS pdf of these
        points (selection_pmf, emitted_analytic, emitter_pdf) must be given the same."""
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
        # The top choice, then (for local lights) the tree's choice with u[:, 0] rescaled.
        k = _pick(self.top_cdf, u[:, 0])
        lo = np.where(k > 0, self.top_cdf[np.maximum(k - 1, 0)], 0.0)
        u0 = np.clip((u[:, 0] - lo) / np.maximum(self.top_pmf[k], 1e-300), 0, 1 - 1e-12)
        entry = np.asarray(self.top_entry, np.int64)[k]
        sel = self.top_pmf[k]
        chosen_tri = np.full(n, -1, np.int64)
        local = np.flatnonzero(entry == -2)
        if len(local):
            em, pm, _ = self.tree.sample(np.take(p, local, axis=0), u0[local],
                                         None if nrm is None else np.take(nrm, local, axis=0))
            entry[local] = np.where(em >= 0, self.leaf_entry[np.maximum(em, 0)], -1)
            sel[local] *= pm
            on_tri = em >= len(self.leaf_entry) - len(self.emitter_tris)
            chosen_tri[local[on_tri]] = self.emitter_tris[em[on_tri] - (len(self.leaf_entry) - len(self.emitter_tris))]
        choice[:] = entry
        slot = np.where(entry >= 0, self.rect_slot[np.maximum(entry, 0)], -1)
        rect_rows = np.flatnonzero(slot >= 0)
        if len(rect_rows):
            k = slot[rect_rows]
            p_i = np.take(p, rect_rows, axis=0).astype(np.float64)
            q, pdf_i = spherical_rectangle(p_i, self.rect_pos[k], self.rect_ax_u[k], self.rect_len_u[k],
                                           self.rect_ax_v[k], self.rect_len_v[k],
                                           u[rect_rows, 1].astype(np.float64), u[rect_rows, 2].astype(np.float64))
            dv = q - p_i
            dl = np.sqrt(g.dot(dv, dv))
            w_i = dv / np.where(dl > 0, dl, 1)[:, None]
            cos_l = -g.dot(w_i, self.rect_n[k])                  # > 0 when p is in front of the light
            ok = (cos_l > 1e-7) & (dl > 0) & np.isfinite(pdf_i)
            g.put_rows(wi, rect_rows, w_i.astype(np.float32))
            dist[rect_rows] = dl
            g.put_rows(Le, rect_rows, (self.rect_radiance[k] * ok[:, None]).astype(np.float32))
            pdf[rect_rows] = np.where(ok, pdf_i, 0) * sel[rect_rows]
        for e in np.unique(entry[(entry >= 0) & (slot < 0)]).tolist():
            idx = np.flatnonzero(entry == e)
            if e == self.emitter_group:
                p_i = np.take(p, idx, axis=0)
                r, (t_i, q_i, qe_i, b1_i, b2_i) = self._sample_emitters(p_i, chosen_tri[idx], u[idx, 1], u[idx, 2])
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
            pdf[idx] = pdf_i * sel[idx]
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

    def _sample_emitters(self, p, tri, u1, u2):
        """Points on the chosen emissive triangles tri (N,) for shading points p (N, 3) float32.  The
        connection is float32 (the difference of two float32 points is correctly rounded), its pdf
        (float64, solid angle, without the choice) too."""
        n = len(p)
        b1, b2 = s.uniform_triangle(u1, u2)
        geo = self.geom
        p0, p1, p2 = (np.take(v, tri, axis=0) for v in (geo.v0, geo.v1, geo.v2))
        by_angle, omega = self._by_solid_angle(p, tri, p0, p1, p2)
        rows = np.flatnonzero(by_angle)
        if len(rows):
            b1 = np.asarray(b1, np.float32).copy()
            b2 = np.asarray(b2, np.float32).copy()
            b1[rows], b2[rows] = self._spherical_triangle_points(p[rows], p0[rows], p1[rows], p2[rows],
                                                                 np.take(geo.ng, tri[rows], axis=0), u1[rows], u2[rows])
        b0 = (np.float32(1) - b1 - b2).astype(np.float32)
        q32 = g.lincomb(b0, p0, b1, p1, b2, p2).astype(np.float32, copy=False)
        q_err = g.point_error_bound(b0, b1, b2, p0, p1, p2).astype(np.float32)
        one = np.float32(1)
        d = q32 - np.asarray(p, np.float32)
        d2 = g.dot(d, d)
        dl = np.sqrt(d2)
        wi = g.scale(d, one / np.where(dl > 0, dl, one))
        cos_l = np.abs(g.dot(wi, np.take(geo.ng, tri, axis=0)))
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            pdf = d2.astype(np.float64) / (geo.area[tri] * cos_l.astype(np.float64))
            pdf = np.where(by_angle, 1.0 / np.where(by_angle, omega, 1.0), pdf)
        ok = (dl > 0) & (cos_l > 1e-7) & np.isfinite(pdf)
        if self.emission_at is not None:
            Le = g.scale(np.asarray(self.emission_at(tri, b1.astype(np.float32), b2.astype(np.float32)), np.float32), ok)
        else:
            Le = g.scale(np.take(self.mt.emission, np.take(geo.material, tri), axis=0), ok)
        return ((wi, dl, Le, np.where(ok, pdf, 0), np.zeros(n, bool)), (tri.astype(np.int32), q32, q_err, b1, b2))

    # Emissive triangles are sampled by the solid angle they subtend where a point is closer to a
    # triangle's centroid than the triangle's longest edge, and by area farther away, where d^2 / cos
    # varies little over the triangle and area sampling costs less.  (Cycles compares the distance to
    # the triangle's plane with the edge, in mixed units; the distance to the centroid keeps points far
    # along the plane, which see the triangle edge-on, on the cheap sampler.)
    MIN_SOLID_ANGLE = 1e-6     # sr: below, float64 Arvo sampling is no better than area sampling

    def _by_solid_angle(self, p, tri, p0=None, p1=None, p2=None):
        """((N,) bool: the triangles tri sampled by solid angle from points p (N, 3), (N,) their solid
        angles there).  A function of (p, tri) alone: sampling and emitter_pdf agree on it."""
        geo = self.geom
        if p0 is None:
            p0, p1, p2 = (np.take(v, tri, axis=0) for v in (geo.v0, geo.v1, geo.v2))
        pd = np.asarray(p, np.float32).astype(np.float64)
        v0, v1, v2 = (np.asarray(v, np.float64) for v in (p0, p1, p2))
        longest2 = np.maximum(np.maximum(g.dot(v1 - v0, v1 - v0), g.dot(v2 - v0, v2 - v0)), g.dot(v2 - v1, v2 - v1))
        to_c = (v0 + v1 + v2) * (1.0 / 3.0) - pd
        near = g.dot(to_c, to_c) < longest2
        # Off the triangle's plane only: on it (a point of the emitter itself) the corners are
        # coplanar with p and the solid-angle formula gives 2 pi instead of 0.
        plane = g.dot(np.take(geo.ng, tri, axis=0).astype(np.float64), v0 - pd)
        near &= np.abs(plane) > 1e-4 * np.sqrt(longest2)
        omega = np.zeros(len(pd))
        rows = np.flatnonzero(near)
        if len(rows):
            a, b, c = (s.unit_rows(v[rows] - pd[rows]) for v in (v0, v1, v2))
            omega[rows] = s.spherical_triangle_solid_angle(a, b, c)
        return near & (omega > self.MIN_SOLID_ANGLE) & np.isfinite(omega), omega

    @staticmethod
    def _spherical_triangle_points(p, p0, p1, p2, ng, u1, u2):
        """Barycentrics (b1, b2 float32) of the points of triangles (p0, p1, p2) seen from p along
        directions uniform in their solid angle (sampling.spherical_triangle)."""
        pd = np.asarray(p, np.float32).astype(np.float64)
        v0, v1, v2 = (np.asarray(v, np.float64) for v in (p0, p1, p2))
        d, _omega = s.spherical_triangle(s.unit_rows(v0 - pd), s.unit_rows(v1 - pd), s.unit_rows(v2 - pd),
                                         np.asarray(u1, np.float64), np.asarray(u2, np.float64))
        n = np.asarray(ng, np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = g.dot(n, v0 - pd) / g.dot(n, d)
        q = pd + np.where(np.isfinite(t), t, 0.0)[:, None] * d
        e1, e2, w = v1 - v0, v2 - v0, q - v0
        d00, d01, d11 = g.dot(e1, e1), g.dot(e1, e2), g.dot(e2, e2)
        d20, d21 = g.dot(w, e1), g.dot(w, e2)
        den = d00 * d11 - d01 * d01
        den = np.where(den != 0, den, 1.0)
        b1 = np.clip((d11 * d20 - d01 * d21) / den, 0.0, 1.0)
        b2 = np.clip((d00 * d21 - d01 * d20) / den, 0.0, 1.0)
        over = b1 + b2
        scale = np.where(over > 1, 1 / np.where(over > 0, over, 1), 1.0)
        return (b1 * scale).astype(np.float32), (b2 * scale).astype(np.float32)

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
        # Disks, ellipses and narrowed spreads (solid-angle rectangles are sampled in sample()).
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
                         where: bool = False, nrm=None):
        """Radiance of analytic lights crossed before t_hit (and after t_min, for the part of a ray
        beyond a transparent surface), with each light's NEE pdf from o for MIS.

        Returns a list of (rows, Le (k, 3), light_pdf (k,)); where: (rows, Le, light_pdf, light
        entry, distance along the ray (inf for the sun)).  nrm: the normals at o (as sample's).  Camera rays see only lights whose object
        has Ray Visibility > Camera on (off by default in Blender).
        """
        after = 0.0 if t_min is None else t_min
        out = []
        o64 = o.astype(np.float64)
        d64 = d.astype(np.float64)
        if len(self.rect_entry):
            out += self._rectangles_hit(o64, d64, t_hit, camera, after, where, nrm)
        for e, L in enumerate(self.analytic):
            if camera and not L.visible_camera:
                continue
            if self.rect_slot[e] >= 0:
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
                out.append((rows, Le, s.uniform_cone_pdf(cos_max) * self.selection_pmf(o64[rows], e, None, g.take_rows(nrm, rows)))
                           + ((e, t[rows]) if where else ()))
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
                pdf = tt * tt / (L.area * cos_l)      # by area (solid-angle rectangles: _rectangles_hit)
                out.append((rows, Le, pdf * self.selection_pmf(o64[rows], e, None, g.take_rows(nrm, rows)))
                           + ((e, tt) if where else ()))
            elif L.type == "SUN" and L.half > DELTA_HALF_ANGLE:
                rows = np.flatnonzero(~np.isfinite(t_hit) & (g.matvec(d64, -L.axis) >= L.cos_half))
                if len(rows) == 0:
                    continue
                Le = np.broadcast_to(L.radiance, (len(rows), 3))
                out.append((rows, Le, np.full(len(rows), s.uniform_cone_pdf(np.array(L.cos_half)) * self.entry_top_pmf[e]))
                           + ((e, np.full(len(rows), np.inf)) if where else ()))
        return out

    def _rect_bvh(self):
        """An Embree BVH of the rectangles (two triangles each, 2k and 2k + 1 for slot k), built at
        the first BSDF ray that needs it."""
        if self._rect_scene is None:
            c, hu, hv = self.rect_pos, 0.5 * self.rect_len_u[:, None] * self.rect_ax_u, 0.5 * self.rect_len_v[:, None] * self.rect_ax_v
            p00, p10, p11, p01 = c - hu - hv, c + hu - hv, c + hu + hv, c - hu + hv
            v0 = np.stack([p00, p00], axis=1).reshape(-1, 3)
            v1 = np.stack([p10, p11], axis=1).reshape(-1, 3)
            v2 = np.stack([p11, p01], axis=1).reshape(-1, 3)
            self._rect_scene = _build_scene(v0.astype(np.float32), v1.astype(np.float32), v2.astype(np.float32), True)
        return self._rect_scene

    def _rectangles_hit(self, o64, d64, t_hit, camera, after, where, nrm=None):
        """emitted_analytic's entries for the solid-angle rectangles: every rectangle whose front a
        ray crosses between after and t_hit.  Embree finds the nearest; rays that hit one go on past
        it (lights do not occlude each other), so a ray seen through a light still finds the next."""
        out = []
        scene = self._rect_bvh()
        n = len(o64)
        t_hit = np.asarray(t_hit, np.float64)
        t_lo = np.broadcast_to(np.asarray(after, np.float64), (n,)).copy()
        todo = np.arange(n)
        found_r, found_k, found_t = [], [], []
        last = np.full(n, -1, np.int64)
        for _ in range(len(self.rect_entry) + 1):
            todo = todo[t_lo[todo] < t_hit[todo]]
            if len(todo) == 0:
                break
            org = (o64[todo] + t_lo[todo, None] * d64[todo]).astype(np.float32)
            dirs = np.ascontiguousarray(d64[todo], np.float32)
            tmax = np.where(np.isfinite(t_hit[todo]), t_hit[todo] - t_lo[todo], RAY_TMAX).astype(np.float32)
            res = scene.run(org, dirs, dists=tmax, output=1)
            hit = res["geomID"] >= 0
            todo, k = todo[hit], (res["primID"][hit] // 2).astype(np.int64)
            t = t_lo[todo] + res["tfar"][hit].astype(np.float64)
            keep = (g.dot(d64[todo], self.rect_n[k]) < 0) & (k != last[todo]) & (t < t_hit[todo])
            if camera:
                keep &= self.rect_camera[k]
            found_r.append(todo[keep])
            found_k.append(k[keep])
            found_t.append(t[keep])
            last[todo] = k
            t_lo[todo] = t * (1 + 1e-6) + 1e-9           # past this rectangle
        rows = np.concatenate(found_r) if found_r else np.zeros(0, np.int64)
        if len(rows) == 0:
            return out
        k = np.concatenate(found_k)
        tt = np.concatenate(found_t)
        o_r = o64[rows]
        pdf = spherical_rectangle(o_r, self.rect_pos[k], self.rect_ax_u[k], self.rect_len_u[k],
                                  self.rect_ax_v[k], self.rect_len_v[k])[1] * self._rect_choice_pmf(o_r, k, g.take_rows(nrm, rows))
        Le = self.rect_radiance[k]
        # One entry per light, so that no row repeats within an entry (callers add with fancy indexing).
        order = np.argsort(k, kind="stable")
        ks, start = np.unique(k[order], return_index=True)
        for j, (kk, a) in enumerate(zip(ks.tolist(), start.tolist())):
            b = start[j + 1] if j + 1 < len(start) else len(order)
            sel = order[a:b]
            e = int(self.rect_entry[kk])
            out.append((rows[sel], Le[sel], pdf[sel]) + ((e, tt[sel]) if where else ()))
        return out

    def emitter_pdf(self, tri: np.ndarray, p_from: np.ndarray, p_hit: np.ndarray, ng_hit: np.ndarray, nrm=None):
        """NEE pdf (solid angle, incl. choice) of reaching emissive triangle tri at p_hit from p_from
        (normals nrm there, as sample's)."""
        if self.emitter_group < 0:
            return np.zeros(len(tri))
        d = p_hit.astype(np.float64) - p_from.astype(np.float64)
        d2 = g.dot(d, d)
        cos_l = np.abs(g.dot(d, ng_hit)) / np.sqrt(np.maximum(d2, 1e-300))
        by_angle, omega = self._by_solid_angle(p_from, tri)
        with np.errstate(divide="ignore", invalid="ignore"):
            pdf = np.where(by_angle, 1.0 / np.where(by_angle, omega, 1.0), d2 / (self.geom.area[tri] * cos_l))
            pdf = self.selection_pmf(p_from, self.emitter_group, tri, nrm) * pdf
        return np.where(np.isfinite(pdf), pdf, 0)

    def world_pdf(self) -> float:
        return self.entry_top_pmf[self.world_entry] / (4 * np.pi) if self.world_entry >= 0 else 0.0
