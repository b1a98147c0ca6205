"""A light tree: choosing one of many local emitters by its importance at the shading point.

Estevez & Kulla, "Importance Sampling of Many Lights with Adaptive Tree Splitting" (HPG 2018), in the
form Cycles (>= 3.5) uses without splitting (kernel/light/tree.h, scene/light_tree.cpp): every node
bounds its emitters by a box, an orientation cone (axis, theta_o: the spread of the emitters' normals,
theta_e: the spread of emission about each normal) and their total energy.  Traversal goes left with
the average of two probabilities, from an upper and from a lower bound of each child's contribution
(energy x cos(theta') / d^2), so neither a near dim cluster nor a far bright one is starved.

The tree here is a complete binary tree in heap layout (node i has children 2i and 2i + 1; leaf j is
node P + j, P a power of two), its leaves are single emitters, and empty leaves have zero energy.  It is built top-down by median splits along the widest axis.  Every level is one vectorized step over all shading points, in
sampling and in pdf evaluation alike; both use the same arithmetic, so the pdf is exactly the
probability with which sample() picks a leaf.

The importance uses the receiver's position and, where the caller gives it, its normal (Cycles'
cos(theta_i') bound: a cluster wholly behind an opaque surface gets none, one low on its horizon
little).  A zero normal means none: a surface that refracts (light arrives from both sides) and the
callers that know no surface.  Sampling and every MIS pdf of one vertex must pass the same normal.
A small share of every step follows energy alone (ENERGY_SHARE), so a leaf of nonzero energy never
gets probability zero from rounding at a bound's edge, nor behind its receiver's normal.
"""
from __future__ import annotations

import numpy as np

from . import geometry as g

ENERGY_SHARE = 0.01      # the part of each step chosen by energy only (defensive, see above)
_ALIGN_EPS = 5e-4        # Cycles' tolerance for "cone a already contains cone b" (light_tree.cpp merge)


def _median_split_order(c: np.ndarray, depth: int) -> np.ndarray:
    """Leaf slot (in [0, 2^depth)) of each of the points c (N, 3), N <= 2^depth: a top-down build
    that splits every node's points at the median of their widest centroid axis, one level at a
    time for all nodes together (a sort per level, no Python loop over nodes)."""
    n = len(c)
    node = np.zeros(n, np.int64)                 # node index within the current level
    for level in range(depth):
        order = np.lexsort((np.zeros(n), node))  # group by node
        nodes, start, count = np.unique(node[order], return_index=True, return_counts=True)
        cs = c[order]
        lo = np.minimum.reduceat(cs, start, axis=0)
        hi = np.maximum.reduceat(cs, start, axis=0)
        axis = np.argmax(hi - lo, axis=1)                       # per node
        slot = np.searchsorted(nodes, node)                     # each point's node row
        key = c[np.arange(n), axis[slot]]
        order = np.lexsort((np.arange(n), key, node))           # by node, then along its axis
        rank = np.empty(n, np.int64)
        first = np.repeat(start, count)                          # groups keep their starts
        rank[order] = np.arange(n) - first
        half = (count[slot] + 1) // 2
        node = 2 * node + (rank >= half)
    return node


def _merge_cones(axis_a, to_a, te_a, e_a, axis_b, to_b, te_b, e_b):
    """Bounding cones of pairs of cones (vectorized Cycles OrientationBounds merge); a cone whose
    energy is zero is empty.  Returns (axis, theta_o, theta_e)."""
    empty_a, empty_b = ~(e_a > 0), ~(e_b > 0)
    swap = to_b > to_a                       # cone a is the one with the greater theta_o
    A = np.where(swap[:, None], axis_b, axis_a)
    B = np.where(swap[:, None], axis_a, axis_b)
    ta = np.where(swap, to_b, to_a)
    tb = np.where(swap, to_a, to_b)
    cos_ab = np.clip(g.dot(A, B), -1.0, 1.0)
    theta_d = np.arccos(cos_ab)
    theta_e = np.maximum(te_a, te_b)
    contains = ta + _ALIGN_EPS >= np.minimum(np.pi, theta_d + tb)
    theta_o = np.minimum(0.5 * (theta_d + ta + tb), np.pi)
    ortho = B - A * cos_ab[:, None]
    on = np.sqrt(g.dot(ortho, ortho))
    ortho = ortho / np.where(on > 0, on, 1.0)[:, None]
    tr = theta_o - ta
    axis = A * np.cos(tr)[:, None] + ortho * np.sin(tr)[:, None]
    # Opposite axes: any axis with theta_o = pi will do (the cone is the sphere).
    opposite = (cos_ab < -0.9995) | (theta_o >= np.pi)
    axis = np.where(opposite[:, None], A, axis)
    theta_o = np.where(opposite, np.pi, theta_o)
    axis = np.where(contains[:, None], A, axis)
    theta_o = np.where(contains, ta, theta_o)
    # Empty sides: the other cone as it is.
    axis = np.where(empty_a[:, None], axis_b, np.where(empty_b[:, None], axis_a, axis))
    theta_o = np.where(empty_a, to_b, np.where(empty_b, to_a, theta_o))
    theta_e = np.where(empty_a, te_b, np.where(empty_b, te_a, theta_e))
    return axis, theta_o, theta_e


class LightTree:
    """Leaves: emitters given by bounding boxes lo, hi (N, 3), energy (N,) >= 0 and orientation
    cones axis (N, 3) unit, theta_o, theta_e (N,) in [0, pi].  leaf_of[i] is emitter i's leaf slot;
    emitter_of[j] the emitter in leaf slot j (-1: empty)."""

    def __init__(self, lo, hi, energy, axis, theta_o, theta_e):
        n = len(energy)
        self.count = n
        self.depth = int(np.ceil(np.log2(n))) if n > 1 else 0
        P = 1 << self.depth
        self.leaves = P
        centroid = 0.5 * (np.asarray(lo, np.float64) + np.asarray(hi, np.float64))
        self.leaf_of = _median_split_order(centroid, self.depth) if n > 1 else np.zeros(n, np.int64)
        self.emitter_of = np.full(P, -1, np.int64)
        self.emitter_of[self.leaf_of] = np.arange(n)
        size = 2 * P
        self.lo = np.full((size, 3), np.inf)
        self.hi = np.full((size, 3), -np.inf)
        self.energy = np.zeros(size)
        self.axis = np.zeros((size, 3))
        self.axis[:, 2] = 1
        self.theta_o = np.zeros(size)
        self.theta_e = np.zeros(size)
        leaf = P + self.leaf_of
        self.lo[leaf] = np.asarray(lo, np.float64)
        self.hi[leaf] = np.asarray(hi, np.float64)
        self.energy[leaf] = np.where(np.isfinite(energy) & (np.asarray(energy) > 0), energy, 0.0)
        self.axis[leaf] = np.asarray(axis, np.float64)
        self.theta_o[leaf] = np.asarray(theta_o, np.float64)
        self.theta_e[leaf] = np.asarray(theta_e, np.float64)
        for level in range(self.depth - 1, -1, -1):          # bottom-up, one level at a time
            i = np.arange(1 << level, 2 << level)
            l, r = 2 * i, 2 * i + 1
            self.lo[i] = np.minimum(self.lo[l], self.lo[r])
            self.hi[i] = np.maximum(self.hi[l], self.hi[r])
            self.energy[i] = self.energy[l] + self.energy[r]
            self.axis[i], self.theta_o[i], self.theta_e[i] = _merge_cones(
                self.axis[l], self.theta_o[l], self.theta_e[l], self.energy[l],
                self.axis[r], self.theta_o[r], self.theta_e[r], self.energy[r])
        # Per node, packed as rows of one array so that a level gathers once: the box centre, half
        # its diagonal squared, the cone axis, cos/sin theta_o, the cone limits, the energy and
        # the box's half extents.
        with np.errstate(invalid="ignore"):
            centre = np.where(np.isfinite(self.lo), 0.5 * (self.lo + self.hi), 0.0)
            ext = np.where(np.isfinite(self.lo), self.hi - centre, 0.0)
        r2 = g.dot(ext, ext)
        t_oe = np.minimum(self.theta_o + self.theta_e, np.pi)
        self.packed = np.stack([
            centre[:, 0], centre[:, 1], centre[:, 2], r2, self.axis[:, 0], self.axis[:, 1], self.axis[:, 2],
            np.cos(self.theta_o), np.sin(self.theta_o), np.cos(t_oe), (self.theta_o + self.theta_e > np.pi).astype(float),
            np.cos(self.theta_e - self.theta_o), self.theta_e - self.theta_o, self.energy / max(self.energy[1], 1e-300),
            0.25 * r2, ext[:, 0], ext[:, 1], ext[:, 2]]).astype(np.float32)
        # float32 (relative to the tree's centre): the importance only ranks, and sampling and pdf
        # evaluation run the same arithmetic, so the pmf stays exactly the sampling probability.
        self.origin = self.packed[:3, 1].astype(np.float64)
        self.packed[:3] = (centre - self.origin).T.astype(np.float32)

    # -- importance (Cycles light_tree_importance) -----------------------------------------------
    def importance(self, p, node: np.ndarray):
        """(max, min) importance (float32) of nodes node (N,) at points p: the three float32 columns
        of the points relative to self.origin, then three columns of receiver normals (or None)."""
        px, py, pz = p[:3]
        (cx, cy, cz, r2, ax, ay, az, cos_o, sin_o, cos_oe, wide, cos_eo, te_minus_to, e,
         quarter_r2, ex, ey, ez) = np.take(self.packed, node, axis=1)
        vx, vy, vz = cx - px, cy - py, cz - pz                      # point to centroid
        d2 = vx * vx + vy * vy + vz * vz
        inv_d = np.float32(1) / np.sqrt(np.where(d2 > 0, d2, np.float32(1)))
        with np.errstate(divide="ignore", invalid="ignore"):
            cos_u = np.where(d2 <= r2, -1.0, np.sqrt(np.maximum(1 - r2 / np.where(d2 > 0, d2, 1.0), 0)))
        sin_u = np.sqrt(np.maximum(1 - cos_u * cos_u, 0))
        cos_t = np.clip(-(ax * vx + ay * vy + az * vz) * inv_d, -1.0, 1.0)
        sin_t = np.sqrt(np.maximum(1 - cos_t * cos_t, 0))
        cos_tmu = cos_t * cos_u + sin_t * sin_u                        # cos(theta - theta_u)
        full = (cos_t >= cos_u) | (cos_tmu >= cos_o)
        partial = ~full & ((wide > 0) | (cos_tmu > cos_oe))
        sin_tmu = np.sqrt(np.maximum(1 - cos_tmu * cos_tmu, 0))
        cos_min_out = np.where(full, 1.0, np.where(partial, cos_tmu * cos_o + sin_tmu * sin_o, 0.0))
        # The distance is at least half the box's radius (Cycles, without splitting).
        e_over_d2 = e / np.maximum(np.maximum(d2, quarter_r2), np.float32(1e-30))
        i_max = np.abs(cos_min_out * e_over_d2)
        cos_tpu = cos_t * cos_u - sin_t * sin_u                        # cos(theta + theta_u)
        lower = (te_minus_to >= 0) & (cos_t >= 0) & (cos_u >= 0) & (cos_tpu >= cos_eo)
        sin_tpu = np.sqrt(np.maximum(1 - cos_tpu * cos_tpu, 0))
        i_min = np.where(lower, np.abs((cos_tpu * cos_o - sin_tpu * sin_o) * e_over_d2), 0.0)
        if p[3] is not None:
            # The receiver's cosine bounds (Cycles): cos(max(theta_i - theta_u, 0)) for the upper,
            # cos(min(theta_i + theta_u, pi/2)) for the lower; none when the box is wholly below.
            nx, ny, nz = p[3:]
            has_n = (nx != 0) | (ny != 0) | (nz != 0)
            cos_i = (nx * vx + ny * vy + nz * vz) * inv_d
            sin_i = np.sqrt(np.maximum(1 - cos_i * cos_i, 0))
            cos_in_max = np.where(cos_i >= cos_u, 1.0, cos_i * cos_u + sin_i * sin_u)
            cos_in_min = np.maximum(cos_i * cos_u - sin_i * sin_u, 0)
            # The box wholly behind the receiver's plane (Cycles' bbox_is_visible): nothing.
            below = (nx * vx + ny * vy + nz * vz) + (np.abs(nx) * ex + np.abs(ny) * ey + np.abs(nz) * ez) <= 0
            behind = (cos_in_max < 0) | below
            i_max = np.where(has_n, np.where(behind, 0.0, i_max * cos_in_max), i_max)
            i_min = np.where(has_n, np.where(behind, 0.0, i_min * cos_in_min), i_min)
        i_max = np.where(np.isfinite(i_max), i_max, 0.0)
        i_min = np.where(np.isfinite(i_min), i_min, 0.0)
        return i_max, i_min

    def _twice(self, p: np.ndarray, nrm=None):
        """The columns of points p (N, 3) relative to the tree's origin, then of the receiver normals
        nrm (N, 3) (None: three Nones), float32, each repeated twice: for both children at once."""
        p = (np.asarray(p, np.float64) - self.origin).astype(np.float32)
        cols = tuple(np.concatenate([p[:, k], p[:, k]]) for k in range(3))
        if nrm is None:
            return cols + (None, None, None)
        nrm = np.asarray(nrm, np.float32)
        return cols + tuple(np.concatenate([nrm[:, k], nrm[:, k]]) for k in range(3))

    def left_probability(self, p2, node: np.ndarray) -> np.ndarray:
        """(N,) probability of going to the left child of inner nodes node at points p2 (_twice)."""
        l = 2 * node
        n = len(node)
        both_max, both_min = self.importance(p2, np.concatenate([l, l + 1]))   # one pass for both children
        lmax, rmax, lmin, rmin = both_max[:n], both_max[n:], both_min[:n], both_min[n:]
        tmax, tmin = lmax + rmax, lmin + rmin
        with np.errstate(divide="ignore", invalid="ignore"):
            p_max = np.where(tmax > 0, lmax / tmax, 0.5)
            p_min = np.where(tmin > 0, lmin / tmin, 0.5 * ((lmax > 0).astype(float) + (rmax == 0)))
            el, er = self.energy[l], self.energy[l + 1]
            p_energy = el / np.maximum(el + er, 1e-300)
        p_tree = np.where(tmax > 0, 0.5 * (p_max + p_min), p_energy)
        return (1 - ENERGY_SHARE) * p_tree + ENERGY_SHARE * p_energy

    def sample(self, p: np.ndarray, u: np.ndarray, nrm=None):
        """Emitters chosen at points p (N, 3) with receiver normals nrm (N, 3; zero rows or None: no
        normal) and uniforms u (N,): (emitter (N,) int64, pmf (N,), u rescaled to [0, 1) for reuse).
        An emitter of -1 (pmf 0) only when all energy is zero."""
        p2 = self._twice(p, nrm)
        u = np.asarray(u, np.float64).copy()
        node = np.ones(len(p), np.int64)
        pmf = np.ones(len(p))
        for _ in range(self.depth):
            pl = self.left_probability(p2, node)
            left = u < pl
            pr = np.where(left, pl, 1 - pl)
            with np.errstate(divide="ignore", invalid="ignore"):
                u = np.where(left, u / pl, (u - pl) / (1 - pl))
            u = np.clip(np.where(np.isfinite(u), u, 0.0), 0.0, 1 - 1e-12)
            pmf *= pr
            node = 2 * node + (~left)
        emitter = self.emitter_of[node - self.leaves]
        pmf = np.where(emitter >= 0, pmf, 0.0)
        return emitter, pmf, u

    def pmf(self, p: np.ndarray, emitter: np.ndarray, nrm=None) -> np.ndarray:
        """(N,) probability that sample(p, nrm) picks emitter (N,) (or one emitter for all rows)."""
        p2 = self._twice(p, nrm)
        leaf = np.broadcast_to(self.leaf_of[np.asarray(emitter)], (len(p),)) + self.leaves
        out = np.ones(len(p))
        for level in range(self.depth):
            node = leaf >> (self.depth - level)
            right = (leaf >> (self.depth - level - 1)) & 1
            pl = self.left_probability(p2, node)
            out *= np.where(right == 1, 1 - pl, pl)
        return out


class FlatSelection:
    """The choice without a tree (Cycles' Light Tree off): a constant pmf over the local emitters,
    half by energy and half uniform over the lights, where all emissive triangles count as one light
    and share their half by energy.  The same interface as LightTree."""

    def __init__(self, energy, group):
        """energy (N,) >= 0; group (N,): emitters of one group share one uniform share (-1: their own)."""
        energy = np.where(np.isfinite(energy) & (np.asarray(energy) > 0), energy, 0.0)
        self.count = len(energy)
        self.depth = 0
        group = np.asarray(group)
        own = group < 0
        keys = np.where(own, -1 - np.arange(self.count), group)
        _, inv = np.unique(keys, return_inverse=True)
        n_groups = inv.max() + 1
        g_energy = np.bincount(inv, energy, minlength=n_groups)
        total = energy.sum()
        share = np.where(g_energy[inv] > 0, energy / np.maximum(g_energy[inv], 1e-300), 0.0)
        pm = (0.5 * energy / total if total > 0 else 0.0) + 0.5 / n_groups * share
        self.energy = np.concatenate([[0.0, energy.sum()], energy])   # node 1 holds the total, as the tree's
        self.table = pm / pm.sum() if pm.sum() > 0 else np.full(self.count, 1.0 / self.count)
        self.cdf = np.cumsum(self.table)
        self.cdf[-1] = 1.0

    def sample(self, p, u, nrm=None):
        u = np.asarray(u, np.float64)
        k = np.minimum(np.searchsorted(self.cdf, u, side="right"), self.count - 1)
        lo = np.where(k > 0, self.cdf[np.maximum(k - 1, 0)], 0.0)
        pm = self.table[k]
        return k, pm, np.clip((u - lo) / np.maximum(pm, 1e-300), 0, 1 - 1e-12)

    def pmf(self, p, emitter, nrm=None):
        return np.broadcast_to(self.table[np.asarray(emitter)], (len(p),)).astype(np.float64)
