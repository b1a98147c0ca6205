"""The named hard cases: scenes that break renderers, each reduced to one measured number and a
criterion it must meet.

Every case renders small images with fixed seeds.  ``tests/test_hard_cases.py`` runs them all in the
default suite; ``python3 build.py hard-cases`` writes the table of case, criterion and measured
value to ``docs/hard_cases.md``.  A case also fails when any pass of any frame it renders holds a
NaN or an infinity (``render``).  Add a case with the ``@case`` decorator: a function returning the
number, the criterion in words and as a predicate.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from restir_gi_core import Camera, Instance, Light, Material, Mesh, RenderSettings, Scene, render_frame
from restir_gi_core.camera import project
from scenes import (box_mesh, cornell_box, divided_room, furnace_sphere, look_at, moved, quad_mesh, scaled_furnace,
                    sphere_mesh, thin_wall, translate)


@dataclass(frozen=True)
class HardCase:
    name: str
    criterion: str
    measure: Callable[[], float]
    check: Callable[[float], bool]
    unit: str = ""


CASES: list = []


def case(name: str, criterion: str, check: Callable[[float], bool], unit: str = ""):
    def register(fn):
        CASES.append(HardCase(name, criterion, fn, check, unit))
        return fn
    return register


class NonFinite(AssertionError):
    pass


def render(scene, settings, history=None):
    """render_frame, failing on any non-finite pass value or a non-finite-sample count."""
    r = render_frame(scene, settings, history=history)
    bad = [k for k, v in r.passes.items() if not np.isfinite(v).all()]
    if bad or r.stats["nonfinite"]:
        raise NonFinite(f"non-finite values in {bad or 'samples'} ({r.stats['nonfinite']} samples zeroed)")
    return r


def frames(build, settings, count, start=1):
    """Consecutive frames with the ReSTIR history carried (every frame checked by render)."""
    out, hist = [], None
    for f in range(start, start + count):
        sc = build(f)
        sc.frame = f
        r = render(sc, settings(f) if callable(settings) else settings, hist)
        hist = r.history
        out.append(r)
    return out


def rgb(r):
    return r.passes["Combined"][..., :3]


def pt(w=24, h=24, **kw):
    return RenderSettings(w, h, **{"samples": 16, "max_bounces": 3, "seed": 1, **kw})


def restir(w=24, h=24, **kw):
    return RenderSettings(w, h, **{"samples": 4, "max_bounces": 3, "seed": 1, "integrator": "restir", **kw})


def both(measure):
    """The worse of a measure under the path tracer and under ReSTIR GI."""
    return max(measure(pt), measure(restir))


def within(x):
    return lambda v: v < x


# -- emitters and scale ------------------------------------------------------------------------
def _hidden_sphere_lamp(diameter, strength):
    """The Cornell box lit by an emissive sphere hidden from the camera behind the block."""
    sc = cornell_box("area")
    sc.lights.clear()
    sc.meshes["lamp"] = sphere_mesh(2)
    sc.materials.append(Material("lamp", diffuse=(0, 0, 0), emission=(strength,) * 3))
    s = diameter / 2
    sc.instances.append(Instance("lamp", translate(-0.3, 0.7, 0.6) @ np.diag([s, s, s, 1]), [len(sc.materials) - 1]))
    return sc


@case("tiny bright emitter", "1 mm emissive sphere of strength 1e6 vs a 10 cm one of equal power: image means "
      "within 5 % (PT and ReSTIR GI)", within(0.05))
def tiny_bright_emitter():
    def m(settings):
        s = settings(samples=32) if settings is pt else settings(samples=8)
        a = rgb(render(_hidden_sphere_lamp(1e-3, 1e6), s)).mean()
        b = rgb(render(_hidden_sphere_lamp(0.1, 1e6 * 1e-4), s)).mean()
        return abs(a / b - 1)
    return both(m)


# Emission 0.5 and albedo 0.5 with 3 bounces: Le sum_{k=0}^{N+1} a^k (tests/test_furnace.py counts bounces as Cycles).
_FURNACE = 0.5 * sum(0.5 ** k for k in range(5))


def _furnace_error(scale, offset=0.0):
    s = lambda settings: abs(rgb(render(scaled_furnace(scale, offset), settings(10, 10, samples=32)))
                             .mean() / _FURNACE - 1)
    return both(s)


@case("huge scene", "the closed furnace (emission 0.5, albedo 0.5) scaled to 1e4 m: within 5 % of the closed form",
      within(0.05))
def huge_scene():
    return _furnace_error(1e4)


@case("tiny scene", "the closed furnace scaled to 1e-3 m: within 5 % of the closed form", within(0.05))
def tiny_scene():
    return _furnace_error(1e-3)


@case("far from the origin", "issue 14's room (1 cm emitter, 1 mm gap, light 3 degrees above the floor) at "
      "(1e5, 7e4, -3e4): image mean within 1 % of the same render at the origin (PT and ReSTIR GI)", within(0.01))
def far_from_origin():
    from scenes import divided_room_means
    def m(settings):
        s = settings(64, 48, samples=64) if settings is pt else settings(64, 48, samples=16)
        off = (1e5, 7e4, -3e4)
        far = divided_room_means(render(divided_room(off), s), divided_room(off), off)[0]
        base = divided_room_means(render(divided_room(), s), divided_room())[0]
        return abs(far / base - 1)
    return both(m)


# -- geometry ---------------------------------------------------------------------------------
@case("thin wall", "no light through a wall of zero thickness: the dark side's brightest pixel (PT and ReSTIR GI, "
      "4 frames)", lambda v: v == 0.0)
def thin_wall_leak():
    def m(settings):
        res = frames(lambda f: thin_wall(), settings(32, 32, samples=2), 4 if settings is restir else 1)
        return max(float(rgb(r)[:, :15].max()) for r in res)
    return both(m)


def _floor_variant(extra):
    sc = cornell_box("area")
    extra(sc)
    return sc


@case("coincident faces", "the floor doubled by an identical coplanar copy: image mean within 2 % of the box's",
      within(0.02))
def coincident_faces():
    def dup(sc):
        sc.instances.append(Instance("floor", np.eye(4), [0]))
    def m(settings):
        return abs(rgb(render(_floor_variant(dup), settings())).mean() / rgb(render(cornell_box("area"), settings())).mean() - 1)
    return both(m)


@case("overlapping faces", "a red copy of the floor coplanar with the white one: image mean between the all-white "
      "and all-red floors' (0 and 1 at the ends; within [-0.05, 1.05])", lambda v: -0.05 <= v <= 1.05)
def overlapping_faces():
    def red_floor(sc):
        sc.instances[0].materials = [1]
    def overlay(sc):
        sc.instances.append(Instance("floor", np.eye(4), [1]))
    s = pt()
    white = rgb(render(cornell_box("area"), s)).mean()
    red = rgb(render(_floor_variant(red_floor), s)).mean()
    both_ = rgb(render(_floor_variant(overlay), s)).mean()
    return float((both_ - white) / (red - white))


@case("flipped normals", "every triangle's winding reversed (surfaces are two-sided): image mean within 2 %",
      within(0.02))
def flipped_normals():
    def flipped():
        sc = cornell_box("area")
        sc.meshes = {k: Mesh(m.positions, m.triangles[:, ::-1].copy()) for k, m in sc.meshes.items()}
        return sc
    return both(lambda settings: abs(rgb(render(flipped(), settings())).mean()
                                     / rgb(render(cornell_box("area"), settings())).mean() - 1))


def _bent_furnace(bend):
    """The furnace sphere with its smooth normals tilted by up to `bend` radians at random."""
    sc = scaled_furnace(1.0)
    mesh = sc.meshes["sphere"]
    rng = np.random.default_rng(3)
    n = mesh.corner_normals.reshape(-1, 3).astype(np.float64)
    n = n + np.tan(bend) * rng.uniform(-1, 1, n.shape) / np.sqrt(3)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    sc.meshes["sphere"] = Mesh(mesh.positions, mesh.triangles, corner_normals=n.reshape(-1, 3, 3))
    return sc


@case("bent shading normals", "the closed furnace with smooth normals tilted up to 60 degrees away from the "
      "faces (rays start below the shading horizon): radiance / closed form, no gain above 1.01 and no loss "
      "below 0.8", lambda v: 0.8 <= v <= 1.01)
def bent_normals():
    vals = [rgb(render(_bent_furnace(np.radians(60)), settings(10, 10, samples=32))).mean() / _FURNACE
            for settings in (pt, restir)]
    return float(max(vals)) if max(vals) > 1.01 else float(min(vals))


@case("degenerate triangles", "zero-area, collinear, NaN and Inf triangles are dropped: the count dropped (5 "
      "expected), image finite", lambda v: v == 5)
def degenerate_triangles():
    sc = cornell_box("mesh")
    p = np.array([[0, 0, 1], [0, 0, 1], [0.5, 0, 1], [1, 0, 1], [np.nan, 0, 1], [0.2, 0.1, 1.2], [np.inf, 0, 1]],
                 np.float32)
    sc.meshes["bad"] = Mesh(p, [[0, 1, 2], [0, 2, 3], [4, 1, 2], [1, 5, 4], [6, 2, 5]])
    sc.materials.append(Material("bad lamp", emission=(100, 100, 100)))
    sc.instances.append(Instance("bad", np.eye(4), [len(sc.materials) - 1]))
    counts = [render(sc, settings()).stats["dropped_triangles"] for settings in (pt, restir)]
    return counts[0] if counts[0] == counts[1] else -1


# -- lights -----------------------------------------------------------------------------------
@case("zero light strength", "every light at strength 0: the brightest pixel (PT and ReSTIR GI)", lambda v: v == 0.0)
def zero_strength():
    sc = cornell_box("area")
    sc.lights[0].strength = (0.0, 0.0, 0.0)
    return both(lambda settings: float(rgb(render(sc, settings())).max()))


@case("negative light strength", "a lamp of strength -40 next to the box's own: not supported, so it is reported "
      "and emits nothing; the largest difference from the image without it (0 expected)", lambda v: v == 0.0)
def negative_strength():
    sc = cornell_box("area")
    sc.lights.append(Light("POINT", (-40.0, -40.0, -40.0), translate(0.3, 0.0, 1.0), name="negative"))
    def m(settings):
        r = render(sc, settings())
        if not any("negative" in w for w in r.stats["warnings"]):
            return float("inf")
        return float(np.abs(rgb(r) - rgb(render(cornell_box("area"), settings()))).max())
    return both(m)


@case("huge light strength", "the box's lamp at 1e30 times its strength: image / 1e30 against the image at 1, "
      "largest relative difference of the mean", within(1e-4))
def huge_strength():
    def m(settings):
        sc = cornell_box("area")
        base = rgb(render(sc, settings())).astype(np.float64).mean()
        sc.lights[0].strength = tuple(1e30 * c for c in sc.lights[0].strength)
        return abs(rgb(render(sc, settings())).astype(np.float64).mean() / 1e30 / base - 1)
    return both(m)


@case("light inside closed geometry", "a bright point lamp inside a closed box, the camera outside: the brightest "
      "pixel (PT and ReSTIR GI)", lambda v: v == 0.0)
def light_in_a_closed_box():
    sc = Scene(meshes={"box": box_mesh((-0.5, -0.5, 0), (0.5, 0.5, 1), inward=False), "floor": quad_mesh(10)},
               instances=[Instance("box", np.eye(4), [0]), Instance("floor", np.eye(4), [0])],
               materials=[Material("white", diffuse=(0.8, 0.8, 0.8))])
    sc.lights.append(Light("POINT", (1e4, 1e4, 1e4), translate(0, 0, 0.5), radius=0.1))
    sc.camera = Camera(matrix=look_at((0, -4, 2), (0, 0, 0.5)), lens=30)
    return both(lambda settings: float(rgb(render(sc, settings())).max()))


@case("10^6 dynamic range", "two rooms split by a wall, one lamp 1e6 times brighter than the other: the dim room's "
      "mean against the dim room rendered with the bright lamp off, relative difference", within(0.05))
def dynamic_range():
    def rooms(bright):
        sc = Scene(meshes={"room": box_mesh((-2, -1, 0), (2, 1, 2), inward=True),
                           "wall": box_mesh((-0.01, -1, 0), (0.01, 1, 2), inward=False)},
                   instances=[Instance("room", np.eye(4), [0]), Instance("wall", np.eye(4), [0])],
                   materials=[Material("white", diffuse=(0.7, 0.7, 0.7))])
        sc.lights.append(Light("POINT", (bright,) * 3, translate(1, 0, 1.5), radius=0.05, name="bright"))
        sc.lights.append(Light("POINT", (10.0,) * 3, translate(-1, 0, 1.5), radius=0.05, name="dim"))
        sc.camera = Camera(matrix=look_at((-1.0, -0.95, 1.0), (-1.5, 1, 0.5)), lens=20, clip_start=0.01)
        return sc
    def m(settings):
        s = settings(samples=32) if settings is pt else settings(samples=8)
        return abs(rgb(render(rooms(1e7), s)).mean() / rgb(render(rooms(0.0), s)).mean() - 1)
    return both(m)


# -- materials --------------------------------------------------------------------------------
_WHITE_BOUNCES = 4


def _white_furnace(**material):
    sc = furnace_sphere(albedo=1.0, emission=1.0, subdivisions=3)
    sc.materials[0] = Material("white", **{"emission": (1.0, 1.0, 1.0), **material})
    return sc


@case("black furnace", "the closed sphere with albedo 0 and emission 1: the largest difference of a pixel from 1",
      within(1e-6))
def black_furnace():
    sc = furnace_sphere(albedo=0.0, emission=1.0, subdivisions=3)
    return both(lambda settings: float(np.abs(rgb(render(sc, settings(8, 8, samples=4))) - 1).max()))


@case("white furnace", f"the closed sphere with albedo 1 and emission 1, {_WHITE_BOUNCES} bounces: mean / "
      f"{_WHITE_BOUNCES + 2} (the emission seen directly and after each of up to N + 1 segments), relative error",
      within(0.01))
def white_furnace():
    sc = _white_furnace(diffuse=(1.0, 1.0, 1.0))
    return both(lambda settings: abs(rgb(render(sc, settings(8, 8, samples=8, max_bounces=_WHITE_BOUNCES))).mean()
                                     / (_WHITE_BOUNCES + 2) - 1))


def _mirror_furnace(roughness):
    sc = _white_furnace(diffuse=(0.0, 0.0, 0.0), specular=(1.0, 1.0, 1.0), roughness=roughness)
    return [rgb(render(sc, settings(8, 8, samples=8, max_bounces=_WHITE_BOUNCES))).mean() / (_WHITE_BOUNCES + 2)
            for settings in (pt, restir)]


@case("roughness 1e-3", "the white furnace with a GGX mirror of F0 = 1 and roughness 1e-3: mean / closed form, "
      "within 2 %", lambda v: abs(v - 1) < 0.02)
def sharp_mirror():
    v = _mirror_furnace(1e-3)
    return float(max(v, key=lambda x: abs(x - 1)))


def _single_scattering_bounds(roughness, bounces):
    """Bounds on the rough-mirror furnace from Cycles' single-scattering GGX albedo table E(mu):
    the camera sees the sphere head-on (E(1)), later bounces lie between min and max of E."""
    from restir_gi_core import microfacet_lut
    mu = np.linspace(0.0, 1.0, 257)
    E = microfacet_lut.lookup("ggx_E", np.full(len(mu), roughness), mu)
    e1 = float(microfacet_lut.lookup("ggx_E", np.array([roughness]), np.array([1.0]))[0])
    return tuple((1 + e1 * sum(e ** k for k in range(bounces + 1))) / (bounces + 2) for e in (E.min(), E.max()))


@case("roughness 1", "the same furnace at roughness 1, where single-scattering GGX loses energy: mean / closed "
      "form inside the bounds from Cycles' albedo table (1 % slack), and PT and ReSTIR GI within 3 % of each other; "
      "the value is the larger relative distance outside (0: inside)", lambda v: v == 0.0)
def rough_mirror():
    pt_v, restir_v = _mirror_furnace(1.0)
    lo, hi = _single_scattering_bounds(1.0, _WHITE_BOUNCES)
    outside = max(max(lo * 0.99 - v, v - hi * 1.01, 0.0) / lo for v in (pt_v, restir_v))
    return float(max(outside, max(abs(restir_v / pt_v - 1) - 0.03, 0.0)))


# -- camera -----------------------------------------------------------------------------------
@case("grazing camera", "a camera 0.1 mm above a 100 m plane lit straight down by a sun: the plane's pixels against "
      "albedo * irradiance / pi, relative error of their median", within(0.02))
def grazing_camera():
    sc = Scene(meshes={"q": quad_mesh(100)}, instances=[Instance("q", np.eye(4), [0])],
               materials=[Material(diffuse=(0.5, 0.5, 0.5))])
    sc.camera = Camera(matrix=look_at((0, -5, 1e-4), (0, 50, 0)), lens=30, clip_start=1e-5)
    sc.lights.append(Light("SUN", (3.0, 3.0, 3.0), np.eye(4)))      # shines down its local -Z
    expected = 0.5 * 3.0 / np.pi
    def m(settings):
        img = rgb(render(sc, settings(16, 16, samples=4))).mean(axis=2)
        plane = img[img > 0]
        return abs(np.median(plane) / expected - 1) if len(plane) else 1.0
    return both(m)


# -- ReSTIR across frames ---------------------------------------------------------------------
def _switched(frame, on_at=None, off_at=None, scale_at=None):
    sc = cornell_box("area")
    if (on_at is not None and frame < on_at) or (off_at is not None and frame >= off_at):
        sc.lights[0].strength = (0.0, 0.0, 0.0)
    if scale_at is not None and frame >= scale_at:
        sc.lights[0].strength = tuple(100 * c for c in sc.lights[0].strength)
    return sc


def _level(builder, frame, **kw):
    sc = builder(frame)
    return rgb(render(sc, pt(samples=64, seed=99, **kw))).mean()


def _last_frame_against_pt(builder, count):
    """ReSTIR GI over frames 1..count: the last frame's mean against the path tracer's, relative."""
    res = frames(builder, restir(samples=8), count)
    return abs(rgb(res[-1]).mean() / _level(builder, count) - 1)


@case("light switched on", "the box's lamp off on frames 1-4, on from 5 (ReSTIR GI, default refresh): frame 5's "
      "mean against the path tracer's, relative difference", within(0.05))
def light_switched_on():
    b = lambda f: _switched(f, on_at=5)
    return _last_frame_against_pt(b, 5)


@case("light switched off", "the box's lamp on for frames 1-3, off from 4: the brightest pixel of frames 4-6",
      lambda v: v == 0.0)
def light_switched_off():
    res = frames(lambda f: _switched(f, off_at=4), restir(), 6)
    return max(float(rgb(r).max()) for r in res[3:])


@case("100x brightness jump", "the lamp 100 times brighter from frame 5: frame 5's mean against the path tracer's",
      within(0.05))
def brightness_jump():
    b = lambda f: _switched(f, scale_at=5)
    return _last_frame_against_pt(b, 5)


@case("camera cut", "the camera jumps to the opposite side of the box on frame 4 (the same camera object, so no "
      "reset): frame 4's mean against the path tracer's, relative difference", within(0.05))
def camera_cut():
    def b(f):
        sc = cornell_box("area")
        if f >= 4:
            sc.camera.matrix = look_at((0.0, 0.9, 1.9), (0.3, -1.0, 0.2))
        return sc
    return _last_frame_against_pt(b, 4)


@case("teleporting object", "the block jumps 0.9 m on frame 4: frame 4's mean where the block was, against the "
      "path tracer's, relative difference", within(0.05))
def teleport():
    def b(f):
        sc = cornell_box("area")
        if f >= 4:
            sc.instances[5].matrix = translate(0.9, -0.3, 0)
        return sc
    res = frames(b, restir(samples=8), 4)
    sl = (slice(8, 22), slice(4, 12))       # rows, columns of the block's first position
    ref = rgb(render(b(4), pt(samples=128, seed=5)))[sl].mean()
    return abs(rgb(res[3])[sl].mean() / ref - 1)


@case("1000 frames", "1000 frames of a static box (ReSTIR GI, M cap 20, age 30): the largest of max M / 20 and max "
      "age / 30 over every frame's history (<= 1), every frame finite", lambda v: 0 < v <= 1.0)
def thousand_frames():
    s = RenderSettings(4, 4, samples=1, max_bounces=1, seed=3, integrator="restir", restir_m_cap=20, restir_max_age=30)
    hist, worst = None, 0.0
    for f in range(1, 1001):
        sc = cornell_box("area")
        sc.frame = f
        r = render(sc, s, hist)
        hist = r.history
        for ch in hist.chains:
            t = ch.temporal
            if not (np.isfinite(t.W).all() and np.all(t.W >= 0)):
                return float("inf")
            worst = max(worst, t.M.max() / 20, t.age.max() / 30)
    return float(worst)


@case("close reconnection", "a 0.4 m cube floating 1 mm above the floor and 1 mm from the back wall (reconnection "
      "distances near zero, Jacobians extreme): ReSTIR GI's mean over frames 2-4 against the path tracer's, "
      "relative difference", within(0.05))
def close_reconnection():
    def b(f):
        sc = cornell_box("area")
        sc.meshes["cube"] = box_mesh((0.2, 0.599, 0.001), (0.6, 0.999, 0.401), inward=False)
        sc.instances.append(Instance("cube", np.eye(4), [0]))
        return sc
    res = frames(b, restir(samples=8), 4)
    ref = rgb(render(b(4), pt(samples=128, seed=5))).mean()
    return abs(np.mean([rgb(r).mean() for r in res[1:]]) / ref - 1)


def _glass_and_small_lamp(frame):
    """glass_box (a smooth glass ball rolling past the block) with its area lamp dimmed to 1/10 and
    a 2 cm lamp of 30 W above the ball: caustics on the floor, the lamp seen through the ball."""
    from scenes import glass_box
    sc = glass_box(frame)
    sc.lights[0].strength = tuple(0.1 * c for c in sc.lights[0].strength)
    sc.lights.append(Light("POINT", (30.0,) * 3, translate(-0.35, -0.5, 1.2), radius=0.01, name="small"))
    return sc


@case("near-zero light pdf", "an area lamp standing on its edge 0.1 mm above the floor, facing along it (floor "
      "points next to it see the lamp edge-on: solid-angle pdfs near zero and infinity): ReSTIR GI's mean over "
      "frames 2-4 against the path tracer's at 512 spp, relative difference", within(0.05))
def near_zero_pdf():
    def b(f):
        sc = cornell_box("area")
        stand = np.eye(4)
        stand[:3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]     # local -Z (its emitting side) along +y
        stand[:3, 3] = (0.0, -0.6, 0.3001)                       # 0.6 m square: its lower edge at z = 1e-4
        sc.lights[0] = Light("AREA", (40.0, 40.0, 40.0), stand, size=0.6, name="standing")
        return sc
    ref = rgb(render(b(4), pt(samples=512, seed=5))).mean()
    res = frames(b, restir(samples=16), 4)
    return abs(np.mean([rgb(r).mean() for r in res[1:]]) / ref - 1)


@case("caustic through glass", "a 2 cm lamp above a rolling glass ball, 8 frames of ReSTIR GI: frame 8's brightest "
      "pixel over the path tracer's at 16 spp (fireflies that spread and persist under reuse stand out)",
      within(2.0))
def caustic():
    res = frames(_glass_and_small_lamp, restir(32, 32, samples=4), 8)
    ref = rgb(render(_glass_and_small_lamp(8), pt(32, 32, samples=16, seed=7)))
    return float(rgb(res[-1]).mean(axis=2).max() / ref.mean(axis=2).max())


# -- the table ---------------------------------------------------------------------------------
def _fmt(v) -> str:
    if isinstance(v, (int, np.integer)) or (isinstance(v, float) and v.is_integer() and abs(v) < 1e6):
        return f"{v:g}"
    return f"{v:.3g}"


def table(cases=None, progress=None) -> tuple:
    """(markdown table, failed case names) of every case (or of `cases`), measured now."""
    import time
    rows, failed = [], []
    for c in cases or CASES:
        t0 = time.perf_counter()
        try:
            value = c.measure()
            ok = bool(c.check(value))
            shown = _fmt(value)
        except Exception as e:          # a crash or a non-finite image is a failed case, shown as such
            ok, shown = False, f"error: {type(e).__name__}: {e}"
        seconds = time.perf_counter() - t0
        if not ok:
            failed.append(c.name)
        cell = lambda text: str(text).replace("|", "\\|")        # a table cell may not hold a bare |
        rows.append(f"| {cell(c.name)} | {cell(c.criterion)} | {cell(shown)} | {'pass' if ok else '**FAIL**'} | "
                    f"{seconds:.1f} |")
        if progress:
            progress(c.name, ok, seconds)
    head = ("| case | criterion | measured | result | seconds |\n|---|---|---|---|---|\n")
    return head + "\n".join(rows) + "\n", failed


def main(argv=None) -> int:
    import argparse
    import os
    import platform
    ap = argparse.ArgumentParser(prog="build.py hard-cases", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=os.path.join("docs", "hard_cases.md"), help="the Markdown file to write")
    ap.add_argument("--case", action="append", default=[], help="only this case (repeatable)")
    a = ap.parse_args(argv)
    chosen = [c for c in CASES if not a.case or c.name in a.case]
    if a.case and len(chosen) != len(a.case):
        ap.error(f"unknown case: {sorted(set(a.case) - {c.name for c in CASES})}")
    try:
        from tqdm import tqdm
        bar = tqdm(total=len(chosen), unit="case")
        progress = lambda name, ok, s: (bar.set_postfix_str(name), bar.update(1))
    except ImportError:
        bar, progress = None, lambda name, ok, s: print(f"{name}: {'pass' if ok else 'FAIL'} ({s:.1f} s)")
    text, failed = table(chosen, progress)
    if bar is not None:
        bar.close()
    doc = ("# Hard cases\n\nWritten by `python3 build.py hard-cases` (tests/hard_cases.py; the default test suite "
           "runs the same cases in tests/test_hard_cases.py). Each case renders small images with fixed seeds; a "
           "case also fails if any frame it renders has a NaN or an infinity in any pass. Measured on "
           f"{platform.machine()} with {os.cpu_count()} cores, Python {platform.python_version()}.\n\n" + text)
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    with open(a.out, "w") as f:
        f.write(doc)
    print(f"{len(chosen) - len(failed)} of {len(chosen)} cases pass; wrote {a.out}")
    for name in failed:
        print(f"FAILED: {name}")
    return 1 if failed else 0


if __name__ == "__main__":
    import sys
    sys.exit(main())
