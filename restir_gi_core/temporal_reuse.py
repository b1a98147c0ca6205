"""Temporal reuse across animation frames (Ouyang et al. 2021, Alg. 3).

The previous frame's reservoir is found by exact motion: the current visible point's
(instance, primitive, barycentrics) is evaluated on the previous frame's geometry and projected with
the previous camera.  Disocclusion is tested with gbuffer.similar (normal, relative depth, material,
all scale-free).  The
stored sample point x_s is re-posed onto the current geometry the same way, its L_o optionally
replayed, and the two candidates are combined with pairwise MIS (unbiased: visibility in each
frame's own geometry) or 1/M (biased).
"""
from __future__ import annotations

import numpy as np

from . import geometry as g
from .camera import project
from .gbuffer import similar
from .path_tracer import replay_suffix
from .reservoir import Reservoirs
from .resampling import combine
from .rng import mix64
from .shift import jacobian_from_terms, jacobian_ok, reconnection, specular_x_s, splits_specular_bounces, visible
from .tracer import Surface, barycentric_point


def interpolate(geom, tri, b1, b2):
    """The float32 point at barycentrics (b1, b2) of flat triangles tri (tracer.barycentric_point)."""
    return barycentric_point(geom, tri, b1, b2)[0]


def hash_rows(rows: np.ndarray, hist_seed: int) -> np.ndarray:
    """A fixed per-pixel phase in [0, 2^16) for staggering history restarts."""
    with np.errstate(over="ignore"):
        return (mix64(rows.astype(np.uint64) ^ np.uint64(hist_seed * 0x9E3779B1 & 0xFFFFFFFF)) >> np.uint64(48)).astype(np.int64)


def receiver_independent(ctx, tri, b1, b2, side, xs, receivers) -> np.ndarray:
    """(N,) bool: the suffix from x_s (flat triangle tri, barycentrics b1, b2, oriented side) gives
    the same L_o towards each of the receivers (list of (N, 3) points).  True for a Lambertian x_s
    whose shading normal faces every receiver: its lobe depends on the direction to the receiver
    only through that cosine (bsdf.evaluate_diffuse), and its flat shading normal always
    faces a receiver on the sample's side; an interpolated one need not."""
    geom = ctx.geom
    mat = np.take(geom.material, tri)
    ok = ~ctx.mt.has_microfacet[mat]
    mapped = [m for m, inputs in ctx.mt.textured.items() if "normal" in inputs]
    if mapped:      # a bump- or normal-mapped lobe depends on the direction to the receiver
        ok &= ~np.isin(mat, mapped)
    smooth = np.flatnonzero(ok & np.take(geom.smooth, tri))
    if len(smooth):
        surf = Surface.at(geom, tri[smooth], b1[smooth], b2[smooth])
        ng = g.scale(surf.ng.astype(np.float64), side[smooth])
        ns = surf.ns.astype(np.float64)
        ns = g.scale(ns, np.where(g.dot(ns, ng) < 0, -1.0, 1.0))      # as shading_frame orients it
        xs_s = np.take(xs, smooth, axis=0)
        for xv in receivers:
            ok[smooth] &= g.dot(np.take(xv, smooth, axis=0).astype(np.float64) - xs_s, ns) > 0
    return ok


def replay_needed(ctx, change, store: Reservoirs, idx, tri, b1, b2, side, xs, receivers) -> np.ndarray:
    """(N,) bool: must the suffixes recorded in reservoirs `store` (rows idx; from x_s: flat triangle
    tri, barycentrics, side, position) be replayed for the other frame's receiver?  Not where L_o
    does not depend on the receiver (receiver_independent, for both `receivers`) and nothing along
    the path changed (path_record.SceneChange); change None: every replay is needed."""
    need = np.ones(len(tri), bool)
    if change is None or len(tri) == 0:
        return need
    rows = np.flatnonzero(receiver_independent(ctx, tri, b1, b2, side, xs, receivers))
    sel = np.take(idx, rows)
    # The recorded points are read in place (pt_rows): only the segments tested are gathered.
    need[rows] = ~change.unchanged(store.path_pt, np.take(store.path_kind, sel, axis=0),
                                   np.take(store.path_tri, sel, axis=0), pt_rows=sel)
    return need


def previous_pixels(ctx, gbuf, hist, chain_prev, maps):
    """(rows, pp): the pixels of gbuf whose visible point was seen in the previous frame, and the
    previous frame's pixel that saw it (exact motion: the point's instance, primitive and
    barycentrics on the previous geometry, projected with the previous camera; disocclusion by
    gbuffer.similar on that pixel's G-buffer)."""
    s = ctx.settings
    c2p, _p2c = maps
    pg = hist.geom
    W_, H_ = s.width, s.height
    rows = np.flatnonzero(gbuf.valid)
    empty = np.zeros(0, np.int64)
    if len(rows) == 0 or pg.count == 0:
        return empty, empty
    pinst = c2p[gbuf.inst[rows]]
    ptri = pg.flat_index(pinst, gbuf.prim[rows])
    ok = ptri >= 0
    rows, ptri = rows[ok], ptri[ok]
    xv_prev = interpolate(pg, ptri, gbuf.b1[rows], gbuf.b2[rows])
    col, row, dexp = project(hist.camera, W_, H_, xv_prev, s.pixel_aspect)
    inside = (col >= 0) & (col < W_) & (row >= 0) & (row < H_) & (dexp > 0)
    rows, ptri, dexp = rows[inside], ptri[inside], dexp[inside]
    pp = (np.floor(row[inside]).astype(np.int64) * W_ + np.floor(col[inside]).astype(np.int64))
    pgb = chain_prev.gbuf
    # The point's previous-frame normal, turned to the side this pixel sees (recv.ng faces the camera).
    side = np.where(g.dot(np.take(ctx.geom.ng, np.take(gbuf.tri, rows), axis=0),
                          np.take(gbuf.recv.ng, rows, axis=0)) < 0, np.float32(-1), np.float32(1))
    ng_prev = g.scale(np.take(pg.ng, ptri, axis=0), side)
    ok = pgb.valid[pp] & similar(ng_prev, dexp, np.take(gbuf.recv.material, rows),
                                 np.take(pgb.recv.ng, pp, axis=0), pgb.depth[pp], pgb.recv.material[pp])
    return rows[ok], pp[ok]


def temporal_pass(ctx, gbuf, canon: Reservoirs, hist, chain_prev, maps, u, refresh: bool, stats, first_pixel: int = 0,
                  change=None):
    """The temporal reservoirs of this frame, written over ``canon`` (returned): the canonical
    reservoir stays where nothing is reused.  In place because nothing reads a pixel's canonical
    reservoir after its temporal pass, and a copy plus the join of the chunks' copies moved the
    path records (most of a reservoir's bytes) twice per frame.

    gbuf, canon and u may be a range of the frame's pixels starting at first_pixel (parallel.py);
    the previous frame's buffers are always whole frames.  change: the path_record.SceneChange
    between the two frames (None: replay every suffix when refreshing)."""
    s = ctx.settings
    frame = hist.frame + 1
    out = canon
    c2p, p2c = maps
    pg = hist.geom
    rows, pp = previous_pixels(ctx, gbuf, hist, chain_prev, maps)
    if len(rows) == 0:
        return out
    pgb = chain_prev.gbuf
    prev_res = chain_prev.temporal
    # The MIS technique set may depend on geometry only, never on the stored sample: a previous
    # reservoir that cannot be shifted (empty, too glossy, its object gone, J rejected) still takes
    # part with zero contribution.  The age limit is a per-pixel history restart on a fixed schedule
    # (independent of the sample), so sample age stays <= restir_max_age without biasing the MIS.
    restart = (hash_rows(rows + first_pixel, hist_seed=ctx.settings.seed) + frame) % s.restir_max_age == 0
    keep = (prev_res.M[pp] > 0) & ~restart
    rows, pp = rows[keep], pp[keep]
    if len(rows) == 0:
        return out
    R = prev_res.take(pp, paths=False)      # path records are read from prev_res where needed
    cinst = np.where(R.s_inst >= 0, p2c[np.maximum(R.s_inst, 0)], -1)
    ctri = ctx.geom.flat_index(cinst, R.s_prim)
    ptri_s = pg.flat_index(R.s_inst, R.s_prim)
    movable = R.has_sample & R.s_rough & (ctri >= 0) & (ptri_s >= 0)
    if splits_specular_bounces(ctx, s.restir_direct_samples) and movable.any():
        # Light through a specular x_s is the direct-light paths' (restir_gi.initial_candidates):
        # a sample whose x_s has become specular since (an animated material) carries none.
        mv = np.flatnonzero(movable)
        movable[mv] = ~specular_x_s(ctx, Surface.at(ctx.geom, ctri[mv], R.s_b1[mv], R.s_b2[mv]))
    ctri_safe = np.where(movable, ctri, 0)
    xs_t = np.where(movable[:, None], interpolate(ctx.geom, ctri_safe, R.s_b1, R.s_b2), R.xs)
    ns_t = np.where(movable[:, None], g.scale(np.take(ctx.geom.ng, ctri_safe, axis=0), R.s_side), R.ns)
    area_ratio = np.where(movable, ctx.geom.area[ctri_safe] / np.maximum(pg.area[np.maximum(ptri_s, 0)], 1e-300), 1.0)
    recv_q = gbuf.recv.take(rows, lean=not ctx.plan.glossy)
    recv_p = pgb.recv.take(pp, lean=not ctx.plan.glossy)
    # Lo: the sample's radiance in this frame (replayed if the scene changed); the previous domain's
    # target keeps the previous frame's radiance (R.p_hat: what that reservoir was resampled with).
    Lo = R.Lo.copy()
    mv, replayed_paths = np.zeros(0, np.int64), None
    if refresh and movable.any():
        mv = np.flatnonzero(movable)
        # The sample's L_o was traced (or last verified) from the previous pixel's receiver.
        mv = mv[replay_needed(ctx, change, prev_res, pp[mv], ctri[mv], R.s_b1[mv], R.s_b2[mv], R.s_side[mv],
                              np.take(xs_t, mv, axis=0), [np.take(recv_p.xv, mv, axis=0), np.take(recv_q.xv, mv, axis=0)])]
        stats.replays += len(mv)
        stats.replays_skipped += int(movable.sum()) - len(mv)
        if len(mv):
            L_mv, replayed_paths = replay_suffix(ctx, np.take(recv_q.xv, mv, axis=0), np.take(xs_t, mv, axis=0), ctri[mv],
                                              R.s_b1[mv], R.s_b2[mv], R.s_key[mv])
            g.put_rows(Lo, mv, L_mv)
    radiance_only = s.restir_target == "radiance"
    # The Jacobian's two terms come with the targets at either receiver (shift.reconnection).
    p_q_yt, _, term_q = reconnection(recv_q, xs_t, Lo, ctx.plan.glossy, radiance_only, ns_t, want_fcos=False)
    # The previous domain's target of its own sample is what that frame resampled it with (stored).
    p_t_own, term_p = R.p_hat * R.has_sample, R.jterm
    J_t = jacobian_from_terms(term_q, term_p, area_ratio) * movable
    # Without visibility at this pixel: one ray tests the temporal sample if it is chosen (as in
    # spatial reuse, whose module doc says why that stays unbiased).
    p_q_yt *= jacobian_ok(J_t)
    # The canonical sample shifted into the previous frame's domain (for its MIS weight).
    C = canon.take(rows, paths=False)
    p_c, term_c = C.p_hat * C.has_sample, C.jterm
    p_t_yc = np.zeros(len(rows))
    if s.restir_unbiased:
        cp_inst = np.where(C.s_inst >= 0, c2p[np.maximum(C.s_inst, 0)], -1)
        cp_tri = pg.flat_index(cp_inst, C.s_prim)
        cc_tri = ctx.geom.flat_index(C.s_inst, C.s_prim)
        have = np.flatnonzero(C.has_sample & C.s_rough & (cp_tri >= 0) & (cc_tri >= 0))
        if len(have):
            xs_cp = interpolate(pg, cp_tri[have], C.s_b1[have], C.s_b2[have])
            ns_cp = g.scale(np.take(pg.ng, cp_tri[have], axis=0), C.s_side[have])
            ar = pg.area[cp_tri[have]] / np.maximum(ctx.geom.area[cc_tri[have]], 1e-300)
            rp = recv_p.take(have, lean=not ctx.plan.glossy)
            # The canonical sample's radiance in the previous frame: replay its suffix in the previous
            # scene when the scene changed (exact MIS, so no radiance floor is needed for support).
            L_cp = np.take(C.Lo, have, axis=0)
            if refresh and hist.context is not None:
                # The canonical path was just traced in this frame's scene; where nothing along it
                # changed, its replay in the previous scene would return the same L_o.
                todo = np.flatnonzero(replay_needed(ctx, change, canon, rows[have], cc_tri[have], C.s_b1[have],
                                                    C.s_b2[have], C.s_side[have], np.take(C.xs, have, axis=0),
                                                    [np.take(recv_q.xv, have, axis=0), rp.xv]))
                stats.replays += len(todo)
                stats.replays_skipped += len(have) - len(todo)
                if len(todo):
                    g.put_rows(L_cp, todo, replay_suffix(hist.context, np.take(rp.xv, todo, axis=0), np.take(xs_cp, todo, axis=0),
                                                      cp_tri[have[todo]], C.s_b1[have[todo]], C.s_b2[have[todo]],
                                                      C.s_key[have[todo]], record=False)[0])
            pt, _, term_cp = reconnection(rp, xs_cp, L_cp,
                                          ctx.plan.glossy, radiance_only, ns_cp, want_fcos=False)
            J_c = jacobian_from_terms(term_cp, term_c[have], ar)
            pt *= jacobian_ok(J_c) * J_c
            live = np.flatnonzero(pt > 0)
            if len(live):
                # Visibility in the previous frame's scene (through its transparent surfaces; a
                # history read from disk has only its geometry).
                prev_vis = hist.context.visibility if hist.context is not None else hist.tracer
                pt[live] *= visible(prev_vis, rp, np.take(xs_cp, live, axis=0), np.take(ns_cp, live, axis=0), live)
            p_t_yc[have] = pt
    c_t = np.minimum(R.M, s.restir_m_cap)
    choice, W, M, p_sel, _w = combine(C.M, p_c, C.W, c_t[:, None], p_q_yt[:, None], R.W[:, None], J_t[:, None],
                               p_t_own[:, None], p_t_yc[:, None], u[rows], s.restir_unbiased)
    took = np.flatnonzero(choice == 0)
    if s.restir_unbiased and len(took):
        seen = visible(ctx.visibility, recv_q, np.take(xs_t, took, axis=0), np.take(ns_t, took, axis=0), took)
        W[took] *= seen
        p_sel[took] *= seen
        stats.reused_temporal += int(seen.sum())
    else:
        stats.reused_temporal += len(took)
    o = rows[took]
    for dst, src in ((out.xs, xs_t), (out.ns, ns_t), (out.Lo, Lo)):
        g.put_rows(dst, o, np.take(src, took, axis=0))
    out.s_inst[o], out.s_prim[o] = cinst[took], R.s_prim[took]
    out.s_b1[o], out.s_b2[o], out.s_key[o], out.s_rough[o] = R.s_b1[took], R.s_b2[took], R.s_key[took], R.s_rough[took]
    out.s_side[o] = R.s_side[took]
    # The chosen samples' paths: as stored, or as just replayed.
    took_paths = prev_res.path(pp[took])
    if replayed_paths is not None:
        where = np.full(len(rows), -1)
        where[mv] = np.arange(len(mv))
        w_t = where[took]
        fresh = np.flatnonzero(w_t >= 0)
        took_paths.put(fresh, replayed_paths, w_t[fresh])
    out.set_path(o, took_paths)
    out.age[o] = R.age[took] + 1
    out.W[rows] = W
    out.M[rows] = np.minimum(M, s.restir_m_cap)
    out.wsum[rows] = W * p_sel
    out.p_hat[rows], out.jterm[rows] = p_sel, np.where(choice == 0, term_q, term_c)
    return out

