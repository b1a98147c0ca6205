"""The light tree (restir_gi_core/light_tree.py): its selection pdf is the probability with which NEE
picks each light (chi-square over many lights), its cones bound what they merge, it prefers the
lights that matter at the shading point, and NEE through it stays unbiased.
"""
import numpy as np
import pytest
from scipy import stats

from restir_gi_core import Light, Scene
from restir_gi_core.bsdf import MaterialTable
from restir_gi_core.light_tree import LightTree, _merge_cones
from restir_gi_core.lights import LightSet
from restir_gi_core.scene import Instance, Material, Mesh


def at(x, y, z):
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def many_lights_scene(seed=3, light_tree=True):
    """A ceiling of 40 small downward area lamps and 12 point/spot lights of random power, and 24
    emissive triangles (strips on a wall) of random emission: 76 local emitters."""
    rng = np.random.default_rng(seed)
    lights = []
    for i in range(40):
        x, y = rng.uniform(-4, 4, 2)
        lights.append(Light("AREA", tuple(rng.uniform(5, 50, 3)), at(x, y, 3.0), shape="SQUARE", size=0.2))
    for i in range(12):
        x, y, z = rng.uniform(-4, 4), rng.uniform(-4, 4), rng.uniform(0.5, 2.5)
        kind = "SPOT" if i % 2 else "POINT"
        lights.append(Light(kind, tuple(rng.uniform(5, 50, 3)), at(x, y, z), radius=0.05))
    tris = []
    for i in range(24):
        y0 = -4 + i / 3
        tris += [[[4, y0, 0.5], [4, y0 + 0.3, 0.5], [4, y0, 0.8]]]
    pos = np.array(tris, np.float32).reshape(-1, 3)
    mesh = Mesh(pos, np.arange(len(pos), dtype=np.int32).reshape(-1, 3),
                material_index=np.arange(24, dtype=np.int32) % 3)
    mats = [Material(f"strip{k}", diffuse=(0, 0, 0), emission=tuple(rng.uniform(1, 20, 3))) for k in range(3)]
    sc = Scene(meshes={"strips": mesh}, instances=[Instance("strips", np.eye(4), [0, 1, 2])],
               materials=mats, lights=lights)
    geom = sc.flatten()
    return LightSet(lights, geom, MaterialTable.from_materials(mats), (0, 0, 0), 10.0, light_tree=light_tree), geom


def selection_histogram(ls, geom, p, n, seed, normal=None):
    """Counts of each local emitter picked by NEE at point p (receiver normal `normal`), in the tree's
    emitter order, and the pmf selection_pmf gives each."""
    pts = np.tile(np.asarray(p, np.float32), (n, 1))
    nrm = None if normal is None else np.tile(np.asarray(normal, np.float32), (n, 1))
    one_n = None if normal is None else np.asarray(normal, np.float32)[None, :]
    smp = ls.sample(pts, np.random.default_rng(seed).random((n, 3)).astype(np.float32), nrm)
    k = np.where(smp.light == ls.emitter_group, ls.tree_index_of_tri[np.maximum(smp.tri, 0)],
                 ls.tree_index_of_entry[np.clip(smp.light, 0, len(ls.analytic) - 1)])
    counts = np.bincount(k[smp.light >= 0], minlength=ls.tree.count)
    pmf = np.empty(ls.tree.count)
    one = np.asarray(p, np.float64)[None, :]
    for j, e in enumerate(ls.leaf_entry):
        tri = None
        if e == ls.emitter_group:
            tri = ls.emitter_tris[[j - (ls.tree.count - len(ls.emitter_tris))]]
        pmf[j] = ls.selection_pmf(one, int(e), tri, one_n)[0]
    return counts, pmf


POINTS = [(0.0, 0.0, 0.0), (3.5, -3.0, 0.6), (-3.9, 3.9, 2.9), (0.2, 0.1, 3.3)]
# Receiver normals: none, and one tilted so that some lights lie behind the surface.
NORMALS = [None, (0.6, 0.0, 0.8)]


@pytest.mark.parametrize("light_tree", [True, False])
@pytest.mark.parametrize("normal", NORMALS)
@pytest.mark.parametrize("p", POINTS)
def test_selection_pmf_is_what_sampling_does(p, normal, light_tree):
    """For the tree and for the constant choice of Light Tree off (FlatSelection), with and without
    a receiver normal."""
    ls, geom = many_lights_scene(light_tree=light_tree)
    assert ls.tree.count == 76 and ls.count == 1          # everything is local: one top entry
    n = 400_000
    counts, pmf = selection_histogram(ls, geom, p, n, seed=7, normal=normal)
    assert pmf.sum() == pytest.approx(1.0, abs=1e-9)
    assert counts.sum() == n
    # Chi-square over the emitters (those expected fewer than 5 times pooled into one cell).
    exp = pmf * n
    big = exp >= 5
    obs = np.append(counts[big], counts[~big].sum())
    ex = np.append(exp[big], exp[~big].sum())
    if ex[-1] == 0:
        obs, ex = obs[:-1], ex[:-1]
    assert stats.chisquare(obs, ex).pvalue > 1e-3
    # Negative control: the same counts against a pmf off by a few percent on half the emitters.
    wrong = pmf * np.where(np.arange(len(pmf)) % 2 == 0, 1.04, 0.96)
    wrong /= wrong.sum()
    exw = wrong * n
    obs_w = np.append(counts[big], counts[~big].sum())
    exw = np.append(exw[big], exw[~big].sum())
    if exw[-1] == 0:
        obs_w, exw = obs_w[:-1], exw[:-1]
    assert stats.chisquare(obs_w, exw).pvalue < 1e-6


def test_the_tree_prefers_the_lights_near_the_point():
    """Under a lamp, that lamp is picked far more often than its power share (9x, measured); above the lamps
    (behind their one-sided emission), the lamps are picked only by the defensive energy share."""
    ls, geom = many_lights_scene()
    lamp = 5
    pos = ls.analytic[lamp].pos
    below = (pos + np.array([0, 0, -0.3]))[None, :]
    power_share = ls.analytic[lamp].power / ls.tree.energy[1]
    assert ls.selection_pmf(below, lamp)[0] > 5 * power_share
    above = np.array([[0.0, 0.0, 20.0]])
    lamp_mass = sum(ls.selection_pmf(above, e)[0] for e in range(40))
    assert lamp_mass < 0.1


def test_the_receiver_normal_turns_the_choice_away_from_lights_behind():
    """At a point facing down (away from the ceiling lamps), the normal takes probability from the
    lamps (0.48 of the mass against 0.83 without it, measured: near the top of the tree the point
    lies inside the clusters' bounding spheres, which rule nothing out); facing up they get more."""
    ls, geom = many_lights_scene()
    p = np.array([[0.0, 0.0, 1.0]])
    lamps = lambda nrm: sum(ls.selection_pmf(p, e, None, nrm)[0] for e in range(40))  # noqa: E731
    none = lamps(None)
    down = lamps(np.array([[0, 0, -1]], np.float32))
    up = lamps(np.array([[0, 0, 1]], np.float32))
    assert down < 0.7 * none, (down, none)
    assert up > none, (up, none)
    # A zero normal means none.
    assert lamps(np.zeros((1, 3), np.float32)) == pytest.approx(none, rel=1e-12)


def test_merged_cones_bound_both():
    rng = np.random.default_rng(0)
    n = 20000
    a = rng.normal(size=(n, 3))
    b = rng.normal(size=(n, 3))
    a /= np.linalg.norm(a, axis=1)[:, None]
    b /= np.linalg.norm(b, axis=1)[:, None]
    ta, tb = rng.uniform(0, np.pi, n) * (rng.random(n) < 0.7), rng.uniform(0, np.pi / 2, n)
    ea = np.where(rng.random(n) < 0.05, 0.0, 1.0)
    eb = np.ones(n)
    axis, t_o, _ = _merge_cones(a, ta, np.zeros(n), ea, b, tb, np.zeros(n), eb)
    assert np.allclose(np.linalg.norm(axis, axis=1), 1)

    def angle(x, y):
        return np.arccos(np.clip((x * y).sum(axis=1), -1, 1))
    # Every direction of each (non-empty) input cone lies within the merged cone.
    slack = 1e-3
    full = ea > 0
    # (A cone of theta_o = pi holds every direction, however far its axis is from the input's.)
    assert np.all(np.minimum(angle(axis, a) + ta, np.pi)[full] <= t_o[full] + slack)
    assert np.all(np.minimum(angle(axis, b) + tb, np.pi) <= t_o + slack)
    # Negative control: the cone of b alone does not bound a.
    assert np.mean(angle(b, a)[full] + ta[full] <= tb[full] + slack) < 0.5


def test_every_leaf_has_probability_where_it_can_light():
    """No emitter of nonzero energy gets zero probability anywhere (the tree only ranks)."""
    ls, _ = many_lights_scene()
    rng = np.random.default_rng(2)
    p = rng.uniform(-6, 6, (3000, 3))
    for j in range(ls.tree.count):
        assert np.all(ls.tree.pmf(p, np.full(len(p), j)) > 0)


def test_nee_through_the_tree_is_unbiased():
    """Irradiance at a point from 12 point lights of radius 0 (a closed form) by NEE through the
    tree, weighed with the receiver's normal: within 4 standard errors, while a pmf scaled by 1.05
    is caught."""
    rng = np.random.default_rng(5)
    lights = [Light("POINT", tuple([float(rng.uniform(10, 100))] * 3), at(*rng.uniform([-3, -3, 1], [3, 3, 3])))
              for _ in range(12)]
    ls = LightSet(lights, Scene().flatten(), MaterialTable.from_materials([]), (0, 0, 0), 10.0)
    p = np.array([0.3, -0.2, 0.0])
    nrm = np.array([0.0, 0.0, 1.0])
    exact = 0.0
    for L in lights:
        d = L.matrix[:3, 3] - p
        exact += L.strength[0] / (4 * np.pi) * max(d @ nrm, 0) / np.linalg.norm(d) ** 3
    n = 400_000
    normals = np.tile(nrm.astype(np.float32), (n, 1))
    smp = ls.sample(np.tile(p.astype(np.float32), (n, 1)), rng.random((n, 3)).astype(np.float32), normals)
    cos = np.maximum(smp.wi.astype(float) @ nrm, 0)
    # Point lights are delta: Le is the intensity over d^2 already, the pdf the choice only.
    e = smp.Le[:, 0].astype(float) * cos / smp.pdf
    mean, se = e.mean(), e.std() / np.sqrt(n)
    assert abs(mean - exact) < 4 * se, (mean, exact, se)
    assert abs(mean / 1.05 - exact) > 4 * se
    # The tree's pmf is not the power share: the check above is of the tree, not of a constant.
    shares = np.array([L.strength[0] for L in lights]) / sum(L.strength[0] for L in lights)
    picked = np.array([ls.selection_pmf(p[None], e, None, normals[:1])[0] for e in range(12)])
    assert np.max(np.abs(picked - shares)) > 0.02


def test_a_single_light_needs_no_tree_levels():
    tree = LightTree(np.zeros((1, 3)), np.ones((1, 3)), np.array([2.0]), np.array([[0, 0, 1.0]]),
                     np.array([np.pi]), np.array([np.pi / 2]))
    e, pmf, _ = tree.sample(np.zeros((4, 3)), np.random.default_rng(0).random(4))
    assert tree.depth == 0 and np.all(e == 0) and np.all(pmf == 1)
