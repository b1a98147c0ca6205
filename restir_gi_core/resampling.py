"""What ReSTIR GI resamples with: the target function, the reconnection Jacobian, visibility between
a receiver and a sample point, and pairwise MIS weights with confidences (GRIS, restir reference §3.5).

A *receiver* is the visible point x_v of a pixel in some frame (its G-buffer row); a shift moves a
sample from one receiver to another by reconnecting to the same x_s.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import bsdf
from . import geometry as g
from .geometry import luminance
from .reservoir import columns
from .tracer import SHADOW_EPSILON

# p_hat = (lum(L_o) + delta) * max(eps, lum(f cos)).  eps = 0: a floor on f cos keeps p_hat up at grazing
# angles where the BSDF's sampling pdf (~ cos) goes to 0, so p_hat / pdf -- and W -- is unbounded there;
# with confidence-weighted MIS such a sample, reused, lit a pixel at 400x the scene's level (measured in
# the study's 4-chain animation run).  Without the floor p_hat / pdf = (lum(L_o) + delta) * albedo is
# bounded, and nothing is lost: the integrand f cos L_o is 0 wherever f cos is.
TARGET_FLOOR = 0.0
# delta = 0: support comes from the canonical (fresh) candidate, and the temporal MIS weight uses the previous
# frame's own radiance (replayed there when the scene changed).  A positive delta let zero-radiance samples
# win with W ~ sum(w) / delta, which exploded into fireflies once a replay gave them radiance (measured).
RADIANCE_FLOOR = 0.0
J_MIN, J_MAX = 0.1, 10.0   # reconnection Jacobians outside this range are rejected (both directions)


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

    def take(self, idx, lean: bool = False) -> "Receivers":
        """Rows idx; lean: without the tangent frame (t, b = None) and with only the cosine of wo_local
        ((N, 1)), enough for the target function of a scene without glossy materials (reconnection
        with glossy=False)."""
        if lean:
            return Receivers(np.take(self.xv, idx, axis=0), np.take(self.xv_err, idx), np.take(self.ng, idx, axis=0),
                             np.take(self.ns, idx, axis=0), None, None, np.take(self.wo_local[:, -1], idx)[:, None],
                             np.take(self.material, idx), np.take(self.valid, idx))
        return Receivers(*(np.take(getattr(self, k), idx, axis=0) for k in
                           ("xv", "xv_err", "ng", "ns", "t", "b", "wo_local", "material", "valid")))


def radiance_term(Lo: np.ndarray) -> np.ndarray:
    """The radiance factor of the target function, lum(L_o) + delta, from (N, 3) L_o."""
    return np.maximum(luminance(Lo), 0) + RADIANCE_FLOOR


def reconnection(mt, recv: Receivers, xs: np.ndarray, Lo: np.ndarray, glossy: bool, radiance_only: bool = False,
                 ns: np.ndarray | None = None, want_fcos: bool = True):
    """p_hat of samples (xs, Lo) at receivers, without visibility (see target), f*cos (RGB, zero where
    p_hat is; None unless want_fcos) and the receiver's half of the reconnection Jacobian, cos phi /
    d^2 at x_s (0 where grazing, back-facing or without ns); one connection vector serves all three.
    f*cos is formed channel by channel: the resampling passes need only its luminance.  Lo: (N, 3)
    RGB, or (N,) radiance_term(L_o) when the caller has it already."""
    # float32 throughout (the difference of two float32 points is correctly rounded, so d keeps 24
    # bits relative to its own length however close the points); float64 from the Jacobian term on.
    one = np.float32(1)
    xs = np.asarray(xs, np.float32)
    d = xs - recv.xv
    d2 = g.dot(d, d)
    dist = np.sqrt(d2)
    wi = g.scale(d, one / np.where(dist > 0, dist, one))
    if glossy:
        wi_l = g.to_local(wi, recv.t, recv.b, recv.ns)
        f, _ = bsdf.evaluate(mt, recv.material, recv.wo_local, wi_l, glossy)
        cos_i = wi_l[:, 2]
        f_rgb = [f[:, k] for k in range(3)]
    else:   # Lambertian only: the cosine is all the frame is needed for (Receivers.take lean)
        cos_i = g.dot(wi, recv.ns)
        # bsdf.evaluate_diffuse's value, channel by channel and without its pdf
        lobe = bsdf.diffuse_lobe(recv.wo_local[:, -1], cos_i)
        albedo = np.take(mt.diffuse, recv.material, axis=0)
        f_rgb = [albedo[:, k] * lobe for k in range(3)]
    c = np.maximum(cos_i, 0)
    fc = [f_k * c for f_k in f_rgb]
    ok = recv.valid & (dist > 0) & (g.dot(wi, recv.ng) > 0) & (cos_i > 0)
    if ns is not None:
        cos_s = -g.dot(wi, np.asarray(ns, np.float32))      # at x_s, towards the receiver
        ok &= cos_s > 0
        d2_64 = d2.astype(np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            term = np.where((d2_64 > 0) & (cos_s > 0), cos_s / np.where(d2_64 > 0, d2_64, 1), 0.0)
    else:
        term = np.zeros(len(d2))
    lum_L = Lo if Lo.ndim == 1 else radiance_term(Lo)
    p = lum_L if radiance_only else lum_L * np.maximum(
        TARGET_FLOOR, (0.2126 * fc[0] + 0.7152 * fc[1] + 0.0722 * fc[2]).astype(np.float64))
    p = np.where(ok & np.isfinite(p), p, 0.0)
    fcos = None
    if want_fcos:
        fcos = np.empty((len(p), 3))
        for k in range(3):
            np.multiply(fc[k], ok, out=fcos[:, k])
    return p, fcos, term


def target(mt, recv: Receivers, xs: np.ndarray, Lo: np.ndarray, glossy: bool, radiance_only: bool = False,
           ns: np.ndarray | None = None):
    """p_hat of samples (xs, Lo) at receivers, without visibility; also returns f*cos (RGB).

    Default (issue 3): p_hat = (lum(L_o) + delta) * max(eps, lum(f cos)); radiance_only gives the
    paper's Eq. 10, p_hat = lum(L_o) + delta.  Zero outside the receiver's hemisphere, for invalid
    rows, and (given the sample's oriented normal ns) for receivers behind x_s: L_o belongs to one side.
    """
    p, fcos, _term = reconnection(mt, recv, xs, Lo, glossy, radiance_only, ns)
    return p, fcos


def _term(xs, ns, xv):
    """cos phi / d^2 at x_s towards xv (0 when grazing, back-facing or degenerate)."""
    d = xv.astype(np.float64) - xs
    d2 = g.dot(d, d)
    cos = g.dot(d, ns) / np.sqrt(np.maximum(d2, 1e-300))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where((d2 > 0) & (cos > 0), cos / d2, 0.0)


def jacobian_from_terms(num, den, area_ratio=None) -> np.ndarray:
    """J = num / den from the two receivers' terms (reconnection / _term), 0 where undefined."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        J = np.where(den > 0, num / np.where(den > 0, den, 1), 0.0)
    if area_ratio is not None:
        J = J * area_ratio
    return np.where(np.isfinite(J) & (J > 0), J, 0.0)


def jacobian(xs_src, ns_src, xv_src, xs_dst, ns_dst, xv_dst, area_ratio=None) -> np.ndarray:
    """|J| of the reconnection shift src -> dst (paper Eq. 11, restir reference §4.3):

        J = (cos phi_dst / d_dst^2) / (cos phi_src / d_src^2)   [x (A_dst / A_src) if x_s moved]

    phi is the angle at x_s between its oriented geometric normal and the direction to the receiver.
    It multiplies the reused contribution weight (W_dst = W_src * J).  Grazing, back-facing (the
    receiver behind x_s) or degenerate -> 0.
    """
    return jacobian_from_terms(_term(xs_dst, ns_dst, xv_dst), _term(xs_src, ns_src, xv_src), area_ratio)


def jacobian_ok(J: np.ndarray) -> np.ndarray:
    return (J >= J_MIN) & (J <= J_MAX)


def receiver_origins(recv: Receivers) -> np.ndarray:
    """The start of every visibility ray from these receivers: x_v moved off its surface by its error
    bound to the side its camera-facing geometric normal points to (pbrt-v4 OffsetRayOrigin), which
    is the side of every sample the target accepts (reconnection requires wi . n_g > 0)."""
    return g.offset_ray_origin(recv.xv, recv.xv_err, recv.ng, recv.ng)


def sample_origins(xs: np.ndarray, ns: np.ndarray) -> np.ndarray:
    """The far end of every visibility ray to these samples: x_s moved off its surface to the side of
    its oriented normal n_s (the side L_o leaves from, where every receiver that can see it lies).
    x_s is re-evaluated from barycentrics (float32): its error bound is gamma(7) max |x_s,i|."""
    xs32, ns32 = np.asarray(xs, np.float32), np.asarray(ns, np.float32)
    return g.offset_ray_origin(xs32, g.gamma(7) * g.row_max(np.abs(xs32)), ns32, ns32)


def clear_between(tracer, o: np.ndarray, q: np.ndarray, ok: np.ndarray | None = None) -> np.ndarray:
    """(N,) bool: nothing lies between the offset points o and q (pbrt-v4 SpawnRayTo: the ray stops
    short of q by the shadow epsilon); False where o = q or ok is False.  float32 throughout:
    the difference of two float32 points is correctly rounded."""
    one = np.float32(1)
    seg = q - o
    L = np.sqrt(g.dot(seg, seg))
    ok = (L > 0) if ok is None else ok & (L > 0)
    dirs = g.scale(seg, one / np.where(L > 0, L, one))
    tmax = L * (one - SHADOW_EPSILON)
    if ok.all():
        return ~tracer.occluded(o, dirs, tmax)
    out = np.zeros(len(o), bool)
    cast = np.flatnonzero(ok)
    out[cast] = ~tracer.occluded(np.take(o, cast, axis=0), np.take(dirs, cast, axis=0), tmax[cast])
    return out


def visible(tracer, recv: Receivers, xs: np.ndarray, ns: np.ndarray, rows=None) -> np.ndarray:
    """Is x_s visible from x_v?  Both ends are offset by their error bounds (pbrt-v4 SpawnRayTo).
    rows: the receivers (of recv) the samples xs belong to; None = all, in order.  The resampling
    passes, which test only samples their target accepts, use receiver_origins / sample_origins
    computed once per pass and clear_between instead."""
    if len(xs) == 0:
        return np.zeros(0, bool)
    if rows is None:
        xv, xv_err, ng = recv.xv, recv.xv_err, recv.ng
    else:   # only what the ray needs, not the whole receiver
        xv, xv_err, ng = np.take(recv.xv, rows, axis=0), recv.xv_err[rows], np.take(recv.ng, rows, axis=0)
    d = np.asarray(xs, np.float32) - xv
    # A receiver behind the sample's side cannot see it (x_s is only offset towards its own side).
    front = g.dot(d, np.asarray(ns, np.float32)) < 0
    return clear_between(tracer, g.offset_ray_origin(xv, xv_err, ng, d), sample_origins(xs, ns), front)


def pairwise_weights(c_c, c_i: list, canonical=None, neighbour=None):
    """Pairwise MIS weights with confidences (GRIS / "A Gentle Introduction to ReSTIR" §5), column
    by column (reservoir.columns).

    The canonical technique c (confidence c_c) is split into k equal shares, one paired with each
    neighbour technique i (confidence c_i); pair i carries the share s_i = (c_i + c_c/k) / C of the
    total C = c_c + sum c_i and splits it by a balance heuristic of c_i p_i and (c_c/k) p_c.  At any
    point x the weights of all techniques sum to 1 wherever p_c(x) > 0 (tests/test_resampling.py).

    c_c: (N,); c_i: k columns.  canonical = (p_c(y_c) (N,), [p_i(y_c)]) gives m_c at the canonical
    sample y_c; neighbour = ([p_c(y_i)], [p_i(y_i)]) gives m_i at each neighbour's own sample y_i;
    every p in the measure of the canonical domain.  Returns (m_c or None, [m_i] or None).
    """
    k = len(c_i)
    n = len(c_c)
    if k == 0:
        return (np.ones(n) if canonical is not None else None), ([] if neighbour is not None else None)
    C = c_c + sum(c_i)
    C_safe = np.where(C > 0, C, 1)
    cc_k = c_c / k
    m_c = np.zeros(n) if canonical is not None else None
    m_i = [] if neighbour is not None else None

    def part(num, den, share):
        out = np.zeros(n)
        with np.errstate(divide="ignore", invalid="ignore"):
            np.divide(share * num, den, out=out, where=den > 0)
        return out
    for j in range(k):
        share = (c_i[j] + cc_k) / C_safe
        if canonical is not None:
            b = cc_k * canonical[0]
            m_c += part(b, c_i[j] * canonical[1][j] + b, share)
        if neighbour is not None:
            a = c_i[j] * neighbour[1][j]
            m_i.append(part(a, a + cc_k * neighbour[0][j], share))
    if m_c is not None:
        m_c = np.where(C > 0, m_c, 1.0)
    return m_c, m_i


def pairwise_mis(c_c: np.ndarray, c_i: np.ndarray, pc_at: np.ndarray, pi_at: np.ndarray, which: str):
    """pairwise_weights for (N, k) arrays: which='canonical' returns m_c(x) (N,) for x = the
    canonical sample (pc_at (N,), pi_at (N, k)); which='neighbour' returns m_i(x_i) (N, k) for x_i =
    neighbour i's own sample (pc_at (N, k), pi_at (N, k))."""
    if which == "canonical":
        return pairwise_weights(c_c, columns(c_i), canonical=(pc_at, columns(pi_at)))[0]
    m_i = pairwise_weights(c_c, columns(c_i), neighbour=(columns(pc_at), columns(pi_at)))[1]
    return np.stack(m_i, axis=1) if m_i else np.zeros((len(c_c), 0))
