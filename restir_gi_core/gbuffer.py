"""The per-frame G-buffer of ReSTIR GI: what each pixel's camera ray sees (restir reference §1.2)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import geometry as g
from .path_tracer import shading_frame
from .resampling import Receivers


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

    @classmethod
    def from_hits(cls, ctx, rays, hits, frame=None) -> "GBuffer":
        """frame: (rows, Surface, ng, ns, t, b, wo_local) of the hits as trace_paths recorded them
        (record["frame"]), instead of computing them again."""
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
        if len(idx):
            if frame is None:
                surf = ctx.tracer.surface(hits, idx)
                wo = -np.take(rays.dir, idx, axis=0)
                ng_f, ns_f, t_f, b_f = shading_frame(surf, wo)
                wol_f = g.to_local(wo, t_f, b_f, ns_f)
            else:
                _rows, surf, ng_f, ns_f, t_f, b_f, wol_f = frame
            for dst, src in ((xv, surf.p), (ng, ng_f), (ns, ns_f), (t, t_f), (b, b_f), (wol, wol_f)):
                g.put_rows(dst, idx, src)
            err[idx] = surf.p_error
            mat[idx] = surf.material
            tri[idx] = surf.tri
            inst[idx] = ctx.geom.instance[surf.tri]
            prim[idx] = ctx.geom.primitive[surf.tri]
            b1[idx], b2[idx] = surf.b1, surf.b2
            depth[idx] = rays.z_offset + hits.t[idx].astype(np.float64) * rays.z_per_t[idx]
        valid = tri >= 0
        return cls(valid, tri, inst, prim, b1, b2, depth, Receivers(xv, err, ng, ns, t, b, wol, mat, valid))
