"""The per-frame G-buffer of ReSTIR GI: what each pixel's camera ray sees (its visible point x_v).

ReSTIR GI resamples at x_v (Ouyang et al. 2021, Alg. 2): a *receiver* is the visible point of a pixel in
some frame, with everything the target function needs (``Receivers``).  ``similar`` is the one test
of whether two receivers may reuse each other's samples, shared by temporal and spatial reuse.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import geometry as g
from . import shading
from .bsdf import Lobes
from .shading import shading_frame

# Similarity of two receivers: normals within 25 degrees (the paper's Alg. 4 geometric test) and a
# relative depth difference of at most 10 % (RTXDI's default).  Both are scale-free.
NORMAL_COS = 0.9
REL_DEPTH = 0.1


def similar(ng_a: np.ndarray, depth_a: np.ndarray, mat_a: np.ndarray,
            ng_b: np.ndarray, depth_b: np.ndarray, mat_b: np.ndarray) -> np.ndarray:
    """(N,) bool: receivers a and b may reuse each other's samples: the same material, oriented
    geometric normals within 25 degrees (facing the same side: the two sides of a two-sided surface
    see different light), and view depths within 10 % of the larger.  Depends on the G-buffers only,
    so it can choose the MIS technique set (never the samples)."""
    return ((mat_a == mat_b) & (g.dot(ng_a, ng_b) >= NORMAL_COS)
            & (np.abs(depth_a - depth_b) <= REL_DEPTH * np.maximum(depth_a, depth_b)))


@dataclass
class Receivers:
    """Visible points of a set of pixels: everything the target function needs."""
    xv: np.ndarray       # (N, 3) float32
    xv_err: np.ndarray   # (N,) float32 isotropic error bound of xv
    ng: np.ndarray       # (N, 3) float32 geometric normal facing the camera
    ns: np.ndarray       # (N, 3) float32 shading normal facing the camera
    t: np.ndarray        # shading frame tangents
    b: np.ndarray
    wo_local: np.ndarray  # (N, 3) float32 direction to the camera in the shading frame
    material: np.ndarray  # (N,) int32
    valid: np.ndarray     # (N,) bool: the pixel sees a surface
    lobes: Lobes          # the BSDF there

    def take(self, idx, lean: bool = False) -> "Receivers":
        """Rows idx; lean: without the tangent frame (t, b = None), with only the cosine of wo_local
        ((N, 1)) and only the diffuse albedo, enough for the target function of a scene without
        glossy materials (reconnection with glossy=False)."""
        if lean:
            return Receivers(np.take(self.xv, idx, axis=0), np.take(self.xv_err, idx), np.take(self.ng, idx, axis=0),
                             np.take(self.ns, idx, axis=0), None, None, np.take(self.wo_local[:, -1], idx)[:, None],
                             np.take(self.material, idx), np.take(self.valid, idx), self.lobes.take(idx, lean=True))
        return Receivers(*(np.take(getattr(self, k), idx, axis=0) for k in
                           ("xv", "xv_err", "ng", "ns", "t", "b", "wo_local", "material", "valid")),
                         self.lobes.take(idx))


@dataclass
class GBuffer:
    valid: np.ndarray     # (N,) bool
    tri: np.ndarray       # (N,) int64 flat triangle (-1 miss)
    inst: np.ndarray      # (N,) int32 instance of the visible point
    prim: np.ndarray      # (N,) int32 triangle within its mesh
    b1: np.ndarray        # (N,) float32 barycentrics
    b2: np.ndarray
    depth: np.ndarray     # (N,) float64 view-axis depth (inf on miss)
    recv: Receivers       # x_v, normals, frame, material
    # (N, 3) float32 weight of the camera ray at x_v after the transparent surfaces it passed
    # (transparency.pass_surfaces); None without alpha in the scene.
    weight: np.ndarray | None = None

    @classmethod
    def from_hits(cls, ctx, rays, hits, frame=None) -> "GBuffer":
        """frame: (rows, Surface, ng, ns, t, b, wo_local, Lobes) of the hits as trace_paths recorded
        them (record["frame"]), instead of computing them again."""
        n = len(rays.origin)
        idx = np.flatnonzero(hits.hit) if frame is None else frame[0]
        z3 = np.zeros((n, 3), np.float32)
        xv, ng, ns, t, b, wol = (z3.copy() for _ in range(6))
        err = np.zeros(n, np.float32)
        mat = np.zeros(n, np.int32)
        tri = np.full(n, -1, np.int64)
        inst = np.full(n, -1, np.int32)
        prim = np.full(n, -1, np.int32)
        b1 = np.zeros(n, np.float32)
        b2 = np.zeros(n, np.float32)
        depth = np.full(n, np.inf)
        lob = Lobes.zeros(n, ctx.mt.slots if ctx.plan.glossy else 0, ctx.plan.glossy)
        if len(idx):
            if frame is None:
                wo = -np.take(rays.dir, idx, axis=0)
                surf = shading.surface(ctx, hits, idx, wo)
                ng_f, ns_f, t_f, b_f = shading_frame(surf, wo)
                wol_f = g.to_local(wo, t_f, b_f, ns_f)
                lob_f = shading.lobes(ctx, surf, wo).with_detail(surf, t_f, b_f, ns_f)
            else:
                _rows, surf, ng_f, ns_f, t_f, b_f, wol_f, lob_f = frame
            lob.put(idx, lob_f)
            for dst, src in ((xv, surf.p), (ng, ng_f), (ns, ns_f), (t, t_f), (b, b_f), (wol, wol_f)):
                g.put_rows(dst, idx, src)
            err[idx] = surf.p_error
            mat[idx] = surf.material
            tri[idx] = surf.tri
            inst[idx] = ctx.geom.instance[surf.tri]
            prim[idx] = ctx.geom.primitive[surf.tri]
            b1[idx], b2[idx] = surf.b1, surf.b2
            depth[idx] = rays.depth(idx, hits.t[idx].astype(np.float64))
        valid = tri >= 0
        return cls(valid, tri, inst, prim, b1, b2, depth, Receivers(xv, err, ng, ns, t, b, wol, mat, valid, lob))
