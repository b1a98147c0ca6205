"""Property-based tests (hypothesis) of the core's Scene inputs: whatever transforms, meshes,
materials, lights and resolutions a scene holds, render_frame either renders finite passes of the
asked size or refuses with a RenderError that says what is wrong -- it never crashes.

The examples are derandomized (the same ones on every run), so CI is reproducible; a failure
prints the smallest scene hypothesis found."""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from restir_gi_core import Camera, Instance, Light, Material, Mesh, RenderError, RenderSettings, Scene, render_frame
from scenes import look_at

FUZZ = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

finite_or_not = st.one_of(st.floats(-2.0, 2.0), st.sampled_from([0.0, 1e-30, np.nan, np.inf, -np.inf]))


@st.composite
def transforms(draw, allow_bad=False):
    """A 4x4 matrix: rotation, per-axis scale 1e-4 .. 1e5 (occasionally 0 or mirrored), translation
    up to 1e5; allow_bad: sometimes NaN or Inf entries."""
    angles = draw(st.tuples(*[st.floats(0, 2 * np.pi)] * 3))
    cx, cy, cz = np.cos(angles)
    sx, sy, sz = np.sin(angles)
    rot = (np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]]) @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
           @ np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]]))
    scale = [draw(st.one_of(st.floats(-4, 5).map(lambda e: 10.0 ** e), st.just(0.0), st.just(-1.0)))
             for _ in range(3)]
    m = np.eye(4)
    m[:3, :3] = rot * np.array(scale)
    m[:3, 3] = [draw(st.floats(-1e5, 1e5)) for _ in range(3)]
    if allow_bad and draw(st.integers(0, 9)) == 0:
        m[draw(st.integers(0, 2)), draw(st.integers(0, 3))] = draw(st.sampled_from([np.nan, np.inf]))
    return m


@st.composite
def meshes(draw):
    """Up to 12 triangles over up to 8 vertices: random, duplicated (zero area), collinear, NaN/Inf."""
    nv = draw(st.integers(1, 8))
    p = np.array([[draw(st.one_of(st.floats(-1, 1), st.sampled_from([0.0, 1.0, np.nan, np.inf])))
                   for _ in range(3)] for _ in range(nv)], np.float32)
    nt = draw(st.integers(0, 12))
    tris = np.array([[draw(st.integers(0, nv - 1)) for _ in range(3)] for _ in range(nt)], np.int32).reshape(-1, 3)
    smooth = draw(st.booleans())
    cn = None
    if smooth and nt:
        cn = np.array([[[draw(finite_or_not) for _ in range(3)] for _ in range(3)] for _ in range(nt)], np.float32)
    uv = np.array([[[draw(finite_or_not) for _ in range(2)] for _ in range(3)] for _ in range(nt)], np.float32) \
        if nt and draw(st.booleans()) else None
    return Mesh(p, tris, corner_normals=cn, uvs=uv)


colours = st.tuples(*[st.one_of(st.floats(0, 1), st.sampled_from([0.0, 1.0, 1e6]))] * 3)


@st.composite
def materials(draw):
    return Material(diffuse=draw(colours), specular=draw(st.tuples(*[st.floats(0, 1)] * 3)),
                    roughness=draw(st.one_of(st.floats(0, 1), st.sampled_from([0.0, 1e-3, 1.0]))),
                    emission=draw(st.one_of(st.just((0.0, 0.0, 0.0)), colours)),
                    transparency=draw(st.one_of(st.just((0.0, 0.0, 0.0)), st.tuples(*[st.floats(0, 1)] * 3))))


@st.composite
def lights(draw):
    kind = draw(st.sampled_from(["POINT", "SPOT", "SUN", "AREA"]))
    strength = draw(st.tuples(*[st.one_of(st.floats(0, 100), st.sampled_from([0.0, 1e6, 1e30, -5.0]))] * 3))
    return Light(kind, strength, draw(transforms()), radius=draw(st.sampled_from([0.0, 1e-4, 0.1, 10.0])),
                 spot_size=draw(st.floats(1e-3, np.pi)), spot_blend=draw(st.floats(0, 1)),
                 angle=draw(st.sampled_from([0.0, 1e-4, 0.5, np.pi])),
                 shape=draw(st.sampled_from(["SQUARE", "RECTANGLE", "DISK", "ELLIPSE"])),
                 size=draw(st.sampled_from([0.0, 1e-4, 1.0, 1e3])), size_y=draw(st.sampled_from([0.0, 0.5, 2.0])),
                 spread=draw(st.floats(0, np.pi)), normalize=draw(st.booleans()))


@st.composite
def scenes(draw):
    ms = {f"m{k}": draw(meshes()) for k in range(draw(st.integers(0, 3)))}
    mats = [draw(materials()) for _ in range(draw(st.integers(0, 3)))]
    inst = []
    for k in range(draw(st.integers(0, 4))):
        if not ms:
            break
        slots = draw(st.lists(st.integers(-1, len(mats)), max_size=2))   # out-of-range slots too
        inst.append(Instance(draw(st.sampled_from(sorted(ms))), draw(transforms(allow_bad=True)), slots, f"i{k}"))
    sc = Scene(meshes=ms, instances=inst, materials=mats, lights=[draw(lights()) for _ in range(draw(st.integers(0, 3)))])
    sc.world.color = draw(st.one_of(st.just((0.0, 0.0, 0.0)), st.tuples(*[st.floats(0, 2)] * 3)))
    eye = np.array([draw(st.floats(-1e5, 1e5)) for _ in range(3)]) * draw(st.sampled_from([0.0, 1e-5, 1.0]))
    sc.camera = Camera(matrix=look_at(eye + (0, -3, 1), eye), type=draw(st.sampled_from(["PERSP", "ORTHO"])),
                       lens=draw(st.floats(1, 300)), clip_start=draw(st.sampled_from([1e-6, 0.1, 10.0])),
                       clip_end=draw(st.sampled_from([1.0, 1e3, 1e7])),
                       aperture_size=draw(st.sampled_from([0.0, 0.0, 0.05])))
    return sc


def check(scene, s):
    try:
        r = render_frame(scene, s)
    except RenderError as e:
        assert str(e), "a RenderError must say what is wrong"
        return None
    for name, v in r.passes.items():
        assert v.shape[:2] == (s.height, s.width), name
        assert np.isfinite(v).all(), f"non-finite values in the {name} pass"
    return r


@FUZZ
@given(scenes(), st.integers(1, 17), st.integers(1, 9), st.sampled_from(["pt", "restir"]))
def test_any_scene_renders_finite_or_is_refused(scene, width, height, integrator):
    check(scene, RenderSettings(width, height, samples=1, max_bounces=2, integrator=integrator,
                                restir_di=integrator == "restir" and width % 2 == 1))


@FUZZ
@given(st.lists(scenes(), min_size=2, max_size=3))
def test_any_sequence_of_scenes_keeps_a_valid_history(frames):
    """Consecutive frames of unrelated random scenes through ReSTIR GI: the history of each frame
    is offered to the next, whatever changed."""
    s = RenderSettings(7, 5, samples=1, max_bounces=1, integrator="restir")
    hist = None
    for f, sc in enumerate(frames, start=1):
        sc.frame = f
        try:
            r = render_frame(sc, s, history=hist)
        except RenderError:
            hist = None
            continue
        assert all(np.isfinite(v).all() for v in r.passes.values())
        hist = r.history


def test_the_fuzzer_sees_a_broken_renderer(monkeypatch):
    """Negative control: a renderer that writes a NaN into every Combined pass fails the property."""
    import restir_gi_core.film as film
    real = film.Film.passes

    def broken(self):
        out = real(self)
        out["Combined"][0, 0, 0] = np.nan
        return out
    monkeypatch.setattr(film.Film, "passes", broken)
    with pytest.raises(AssertionError, match="non-finite"):
        test_any_scene_renders_finite_or_is_refused()
