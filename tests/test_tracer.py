"""Ray-origin robustness: zero self-hits for geometry 1e-3..1e3 in size up to 1e5 from the origin,
wherever float32 can hold it (pbrt-v4's offset-origin rule, ``OffsetRayOrigin``), plus embreex
query semantics."""
import zlib

import numpy as np
import pytest

from restir_gi_core import Instance, Mesh, Scene, Material, sampling
from restir_gi_core import geometry as g
from restir_gi_core.tracer import Tracer
from scenes import icosphere

RAYS = 20_000


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    a, b, c, d = q
    return np.array([[a*a+b*b-c*c-d*d, 2*(b*c-a*d), 2*(b*d+a*c)], [2*(b*c+a*d), a*a-b*b+c*c-d*d, 2*(c*d-a*b)],
                     [2*(b*d-a*c), 2*(c*d+a*b), a*a-b*b-c*c+d*d]])


def build(mesh_positions, triangles, center, size, rot):
    p = (mesh_positions * size) @ rot.T + center
    m = Mesh(p.astype(np.float32), triangles)
    sc = Scene(meshes={"m": m}, instances=[Instance("m", np.eye(4), [0])], materials=[Material()])
    geom = sc.flatten()
    return geom, Tracer(geom)


def self_hits(geom, tracer, rng, center, size):
    """Primary rays hit the surface; spawned rays leave into the hemisphere of the side they came from."""
    # Primary ray origins at a distance of several sizes, aimed at random points of random triangles.
    tri = rng.integers(0, geom.count, RAYS)
    b1, b2 = sampling.uniform_triangle(rng.random(RAYS), rng.random(RAYS))
    target = ((1 - b1 - b2)[:, None] * geom.v0[tri] + b1[:, None] * geom.v1[tri] + b2[:, None] * geom.v2[tri])
    o = target + rng.normal(size=(RAYS, 3)) * 3 * size
    d = g.safe_normalize((target - o).astype(np.float64)).astype(np.float32)
    h = tracer.intersect(o.astype(np.float32), d)
    k = np.flatnonzero(h.hit)
    surf = tracer.surface(h, k)
    ng = surf.ng.copy()
    back = g.dot(ng, -d[k]) < 0
    ng[back] = -ng[back]
    t, b = g.orthonormal_basis(ng)
    local = sampling.cosine_hemisphere(rng.random(len(k)).astype(np.float32), rng.random(len(k)).astype(np.float32))
    # Include grazing directions: mix in rays almost tangent to the surface.
    local[::4, 2] = 1e-4
    local[::4] /= np.linalg.norm(local[::4], axis=1, keepdims=True)
    w = g.to_world(local.astype(np.float32), t, b, ng).astype(np.float32)
    origin = g.offset_ray_origin(surf.p, surf.p_error, surf.ng, w)
    h2 = tracer.intersect(origin, w)
    same = h2.hit & (h2.tri == surf.tri)
    # A convex or planar surface can never be hit again after leaving it outward.
    return int(same.sum()), len(k)


CENTERS = [(0, 0, 0), (1e3, 1e3, 1e3), (1e5, -1e5, 3e4), (1e5, 0, 0)]
SIZES = [1e-3, 1.0, 1e3]
# float32 holds a shape only if it spans many steps of the float grid at its position: size at least
# 1e-6 of its distance from the origin (at 1e5 the grid step is 0.0078, so a 1 mm shape collapses).
REPRESENTABLE = [(c, s) for c in CENTERS for s in SIZES if s >= 1e-6 * max(abs(x) for x in c)]


def shape_mesh(shape, rng):
    if shape == "sphere":
        p, f = icosphere(2)
        return p, f, random_rotation(rng)
    p = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    return p, f, np.eye(3) if shape == "axis_quad" else random_rotation(rng)


@pytest.mark.parametrize("center,size", REPRESENTABLE)
@pytest.mark.parametrize("shape", ["quad", "axis_quad", "sphere"])
def test_no_self_hits(center, size, shape):
    rng = np.random.default_rng(zlib.crc32(repr((center, size, shape)).encode()))
    p, f, rot = shape_mesh(shape, rng)
    geom, tracer = build(p, f, np.array(center, float), size, rot)
    try:
        hits, n = self_hits(geom, tracer, rng, np.array(center, float), size)
    finally:
        tracer.close()
    assert n >= 0.9 * RAYS, f"only {n} of {RAYS} primary rays hit: the check would be vacuous"
    # A ray leaving a planar triangle can only hit that same triangle again through float error.
    assert hits == 0, f"{hits} self-hits out of {n} spawned rays"


def test_the_grid_covers_every_size_and_position_float32_can_hold():
    """12 (position, size) pairs, of which float32 cannot hold the 1 mm shapes 1e5 from the origin
    (camera-relative rendering will lift that limit); each runs for three shapes."""
    assert len(REPRESENTABLE) == 10 and {s for _, s in REPRESENTABLE} == set(SIZES)
    assert {c for c, _ in REPRESENTABLE} == set(CENTERS)


def test_offset_is_needed():
    """Negative control: without the offset, spawned rays do hit their own triangle."""
    rng = np.random.default_rng(1)
    p = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)
    geom, tracer = build(p, np.array([[0, 1, 2], [0, 2, 3]]), np.array([1e3, 1e3, 1e3]), 1e3, random_rotation(rng))
    o = np.tile(np.array([1e3, 1e3, 1e3], np.float32), (RAYS, 1))
    d = -g.safe_normalize(rng.normal(size=(RAYS, 3)))
    h = tracer.intersect((o - d * 2e3).astype(np.float32), d.astype(np.float32))
    k = np.flatnonzero(h.hit)
    surf = tracer.surface(h, k)
    w = -d[k].astype(np.float32)        # straight back where they came from
    h2 = tracer.intersect(surf.p, w)   # raw hit point, no offset
    tracer.close()
    assert (h2.hit & (h2.tri == surf.tri)).sum() > 0.05 * len(k)


def test_occlusion_semantics():
    p = np.array([[-1, -1, 1], [1, -1, 1], [0, 1, 1]], np.float32)
    sc = Scene(meshes={"m": Mesh(p, [[0, 1, 2]])}, instances=[Instance("m", np.eye(4), [0])], materials=[Material()])
    tr = Tracer(sc.flatten(), threads=1)
    o = np.zeros((3, 3), np.float32)
    d = np.array([[0, 0, 1], [0, 0, 1], [0, 0, -1]], np.float32)
    tmax = np.array([2.0, 0.5, 2.0], np.float32)
    keep = tmax.copy()
    assert tr.occluded(o, d, tmax).tolist() == [True, False, False]
    assert np.array_equal(tmax, keep), "embreex overwrites dists in place: the tracer must pass a copy"
    h = tr.intersect(o, d)
    assert h.tri.tolist() == [0, 0, -1] and h.t[0] == pytest.approx(1.0)
    tr.close()


def test_two_threads_give_the_same_hits():
    p, f = icosphere(3)
    sc = Scene(meshes={"m": Mesh(p, f)}, instances=[Instance("m", np.eye(4), [0])], materials=[Material()])
    geom = sc.flatten()
    rng = np.random.default_rng(3)
    o = (rng.normal(size=(50_000, 3)) * 0.1).astype(np.float32)
    d = g.safe_normalize(rng.normal(size=(50_000, 3))).astype(np.float32)
    a, b = Tracer(geom, threads=1), Tracer(geom, threads=2)
    ha, hb = a.intersect(o, d), b.intersect(o, d)
    a.close(), b.close()
    assert np.array_equal(ha.tri, hb.tri) and np.array_equal(ha.t, hb.t)


def _spheres_scene(shift):
    """A static icosphere and a second one that moves by `shift` along x."""
    p, f = icosphere(3)
    m = Mesh(p, f)
    return Scene(meshes={"m": m}, instances=[Instance("m", np.eye(4), [0], name="still"),
                                              Instance("m", _translate(1.5 + shift, 0, 0), [0], name="moving")],
                 materials=[Material()])


def _translate(x, y, z):
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def test_static_and_dynamic_bvhs_give_the_closest_hit_of_both():
    from restir_gi_core.tracer import StaticGeometryCache
    cache = StaticGeometryCache()
    Tracer(_spheres_scene(0.0).flatten(), static_cache=cache, split_min=1).close()   # frame 1: learns hashes
    geom = _spheres_scene(0.1).flatten()
    split = Tracer(geom, static_cache=cache, split_min=1)
    assert split.static_triangles == geom.count // 2 and not split.static_reused
    plain = Tracer(geom)
    rng = np.random.default_rng(7)
    o = (rng.normal(size=(40_000, 3)) * 1.5).astype(np.float32)
    d = g.safe_normalize(rng.normal(size=(40_000, 3))).astype(np.float32)
    hs, hp = split.intersect(o, d), plain.intersect(o, d)
    assert (hp.tri >= 0).mean() > 0.1
    assert np.array_equal(hs.tri >= 0, hp.tri >= 0)
    np.testing.assert_allclose(hs.t[hp.tri >= 0], hp.t[hp.tri >= 0], rtol=1e-6)
    assert (hs.tri == hp.tri).mean() > 0.999          # ties on shared edges may pick either triangle
    same = hs.tri == hp.tri
    np.testing.assert_allclose(hs.u[same], hp.u[same], atol=1e-6)
    # Hits from both parts occur, and they map back to the right instance.
    inst = geom.instance[hs.tri[hs.tri >= 0]]
    assert set(np.unique(inst)) == {0, 1}
    tmax = np.full(len(o), 1.0, np.float32)
    assert np.array_equal(split.occluded(o, d, tmax), plain.occluded(o, d, tmax))
    # A third frame with the same static set reuses the static BVH.
    again = Tracer(_spheres_scene(0.2).flatten(), static_cache=cache, split_min=1)
    assert again.static_reused and again.static_triangles == geom.count // 2
    for t in (split, plain, again):
        t.close()


def test_static_bvh_reuse_in_an_animation_leaves_the_images_unchanged(monkeypatch):
    from restir_gi_core import RenderSettings, render_frame, tracer
    from scenes import moving_block_box
    s = RenderSettings(24, 24, samples=1, max_bounces=2, integrator="restir", seed=4)

    def run(split_min):
        monkeypatch.setattr(tracer, "STATIC_SPLIT_MIN_TRIANGLES", split_min)
        tracer.STATIC_CACHE.clear()
        hist, out = None, []
        for f in (1, 2, 3):
            r = render_frame(moving_block_box(f), s, history=hist)
            hist = r.history
            out.append(r)
        return out

    split, plain = run(1), run(10 ** 9)
    assert [r.stats["bvh_static_reused"] for r in split] == [False, False, True]
    # Frame 1 knows nothing of motion: it guesses that every instance big enough stays (all, here).
    assert split[0].stats["bvh_static_triangles"] == split[0].stats["triangles"]
    assert 0 < split[2].stats["bvh_static_triangles"] < split[2].stats["triangles"]
    assert all(r.stats["bvh_static_triangles"] == 0 for r in plain)
    for a, b in zip(split, plain):
        np.testing.assert_allclose(a.passes["Combined"], b.passes["Combined"], rtol=1e-5, atol=1e-6)


def test_the_first_frame_guesses_the_static_part_so_the_second_reuses_it(monkeypatch):
    """Big instances go into the static BVH on frame 1 already: when only a small one moves, frame 2
    finds the static BVH built (without the guess it was built again on frame 2)."""
    from restir_gi_core import Instance, RenderSettings, render_frame, tracer
    from scenes import moving_block_box, sphere_mesh, translate

    def scene(f):
        sc = moving_block_box(f)                       # the 12-triangle block moves, the walls do not
        sc.meshes["ball"] = sphere_mesh(2)             # 320 triangles, static
        sc.instances.append(Instance("ball", translate(0.5, 0.5, 0.3) @ np.diag([0.2, 0.2, 0.2, 1]), [0], "ball"))
        return sc
    monkeypatch.setattr(tracer, "STATIC_SPLIT_MIN_TRIANGLES", 100)
    tracer.STATIC_CACHE.clear()
    s = RenderSettings(16, 16, samples=1, max_bounces=1)
    r1, r2 = render_frame(scene(1), s), render_frame(scene(2), s)
    assert r1.stats["bvh_static_triangles"] == 320 and not r1.stats["bvh_static_reused"]
    assert r2.stats["bvh_static_reused"] and r2.stats["bvh_static_triangles"] >= 320


def test_flattening_reuses_exactly_the_unchanged_instances():
    """FlattenCache: a second frame in which one instance moved and one mesh's texture space changed
    flattens to the same arrays as without the cache, taking only the untouched instances' blocks."""
    from restir_gi_core.scene import FlatGeometry, FlattenCache
    from scenes import moving_block_box
    cache = FlattenCache()
    cache.flatten(moving_block_box(1))
    sc = moving_block_box(2)                       # the block moved
    name = sc.instances[0].mesh
    sc.meshes[name].texspace = ((0.1, 0.2, 0.3), (1.0, 2.0, 3.0))
    got, want = cache.flatten(sc), FlatGeometry.from_scene(sc)
    assert cache.reused == len(sc.instances) - 2
    for k in ("v0", "v1", "v2", "ng", "area", "corner_normals", "smooth", "material", "instance", "primitive",
              "tri_lookup", "inst_texspace", "vertices", "indices", "bounds"):
        assert np.array_equal(getattr(got, k), getattr(want, k)), k
