"""Scene builders for tests (Mitsuba-style): small analytic scenes made in code, no bpy."""
from __future__ import annotations

import numpy as np

from restir_gi_core import Camera, Instance, Light, Material, Mesh, Scene, render_frame


def animate(builder, settings, frames: int, start: int = 1) -> list:
    """Render consecutive frames carrying the ReSTIR history; returns the FrameResults.  builder(f)
    makes frame f's scene; settings: RenderSettings, or settings(f) for the ones of frame f."""
    out, hist = [], None
    for f in range(start, start + frames):
        sc = builder(f)
        sc.frame = f
        r = render_frame(sc, settings(f) if callable(settings) else settings, history=hist)
        hist = r.history
        out.append(r)
    return out


def look_at(eye, target, up=(0, 0, 1)) -> np.ndarray:
    """Blender-style camera matrix: the camera looks down its local -Z, +Y up."""
    eye = np.asarray(eye, float)
    f = np.asarray(target, float) - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    if np.linalg.norm(r) < 1e-9:
        r = np.cross(f, (0, 1, 0))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = r, u, -f, eye
    return m


def translate(x, y, z) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def icosphere(subdivisions: int = 3):
    """Unit icosphere: (positions, triangles) with outward winding."""
    t = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t],
                  [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float)
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
         [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    verts = list(v / np.linalg.norm(v, axis=1, keepdims=True))
    faces = f
    for _ in range(subdivisions):
        cache = {}

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                p = verts[a] + verts[b]
                verts.append(p / np.linalg.norm(p))
                cache[key] = len(verts) - 1
            return cache[key]
        nf = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            nf += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        faces = nf
    return np.array(verts, np.float32), np.array(faces, np.int32)


def sphere_mesh(subdivisions=3, smooth=True, inward=False) -> Mesh:
    p, f = icosphere(subdivisions)
    if inward:
        f = f[:, ::-1].copy()
    cn = p[f] * (-1 if inward else 1) if smooth else None
    return Mesh(p, f, corner_normals=cn)


def quad_mesh(size=1.0) -> Mesh:
    h = size / 2
    p = np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], np.float32)
    return Mesh(p, np.array([[0, 1, 2], [0, 2, 3]], np.int32))


def furnace_sphere(albedo=0.5, emission=0.0, point_intensity=None, subdivisions=4) -> Scene:
    """pbrt-v4's closed-sphere furnace: camera at the centre of an inward unit sphere."""
    mat = Material("furnace", diffuse=(albedo,) * 3, emission=(emission,) * 3)
    sc = Scene(meshes={"sphere": sphere_mesh(subdivisions, inward=True)},
               instances=[Instance("sphere", np.eye(4), [0], "sphere")], materials=[mat])
    sc.camera = Camera(matrix=look_at((0, 0, 0), (1, 0.2, 0.1)), lens=20, clip_start=0.01)
    if point_intensity is not None:
        # Cycles point light: intensity I = P / (4 pi)  =>  P = 4 pi I.
        sc.lights.append(Light("POINT", (4 * np.pi * point_intensity,) * 3, np.eye(4)))
    return sc


def glass_ball_in_furnace() -> Scene:
    """The emitting furnace (emission 0.5, albedo 0.5) with a smooth glass ball filling a third of
    the view: light reaches the glass pixels only through specular chains, evenly from all sides."""
    from restir_gi_core.closures import Closure
    sc = furnace_sphere(albedo=0.5, emission=0.5, subdivisions=3)
    sc.materials.append(Material("glass", closures=(Closure("glass", params={"ior": 1.5}),)))
    sc.meshes["ball"] = sphere_mesh(3)
    m = np.eye(4)
    m[:3, :3] *= 0.25
    m[:3, 3] = 0.6 * np.array([1, 0.2, 0.1]) / np.linalg.norm([1, 0.2, 0.1])
    sc.instances.append(Instance("ball", m, [1], "ball"))
    return sc


def scaled_furnace(scale, offset=0.0) -> Scene:
    """The furnace (emission 0.5, albedo 0.5) scaled by `scale` and moved `offset` along every axis,
    the camera at its centre with clip distances to match."""
    sc = furnace_sphere(albedo=0.5, emission=0.5, subdivisions=3)
    m = np.eye(4) * scale
    m[3, 3] = 1
    m[:3, 3] = offset
    sc.instances[0].matrix = m
    sc.camera.matrix[:3, 3] = offset
    sc.camera.clip_start = 0.01 * scale
    sc.camera.clip_end = 10 * scale
    return sc


def box_mesh(lo, hi, inward=True) -> Mesh:
    """Axis-aligned box as 12 triangles (normals inward when inward=True)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    c = np.array([[lo[0], lo[1], lo[2]], [hi[0], lo[1], lo[2]], [hi[0], hi[1], lo[2]], [lo[0], hi[1], lo[2]],
                  [lo[0], lo[1], hi[2]], [hi[0], lo[1], hi[2]], [hi[0], hi[1], hi[2]], [lo[0], hi[1], hi[2]]],
                 np.float32)
    quads = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [1, 2, 6, 5], [0, 4, 7, 3]]
    tris = []
    for a, b, cc, d in quads:
        tris += [[a, b, cc], [a, cc, d]]
    t = np.array(tris, np.int32)
    if not inward:
        t = t[:, ::-1].copy()
    return Mesh(c, t)


def cornell_box(light="area") -> Scene:
    """A small diffuse Cornell-style box (2 x 2 x 2, open front) lit by an area light or an emissive quad."""
    white = Material("white", diffuse=(0.73, 0.73, 0.73))
    red = Material("red", diffuse=(0.65, 0.05, 0.05))
    green = Material("green", diffuse=(0.12, 0.45, 0.15))
    lamp = Material("lamp", diffuse=(0, 0, 0), emission=(12, 12, 12))
    def q(p):
        return Mesh(np.array(p, np.float32), np.array([[0, 1, 2], [0, 2, 3]], np.int32))
    meshes = {
        "floor": q([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]),
        "ceiling": q([[-1, -1, 2], [-1, 1, 2], [1, 1, 2], [1, -1, 2]]),
        "back": q([[-1, 1, 0], [1, 1, 0], [1, 1, 2], [-1, 1, 2]]),
        "left": q([[-1, -1, 0], [-1, 1, 0], [-1, 1, 2], [-1, -1, 2]]),
        "right": q([[1, -1, 0], [1, -1, 2], [1, 1, 2], [1, 1, 0]]),
        "block": box_mesh((-0.6, -0.1, 0), (0.0, 0.5, 1.2), inward=False),
    }
    mats = [white, red, green, lamp]
    inst = [Instance("floor", np.eye(4), [0]), Instance("ceiling", np.eye(4), [0]), Instance("back", np.eye(4), [0]),
            Instance("left", np.eye(4), [1]), Instance("right", np.eye(4), [2]), Instance("block", np.eye(4), [0])]
    sc = Scene(meshes=meshes, instances=inst, materials=mats)
    if light == "area":
        m = translate(0, 0, 1.98)  # area light faces down (local -Z)
        sc.lights.append(Light("AREA", (40, 40, 40), m, shape="SQUARE", size=0.6))
    else:
        meshes["lamp"] = q([[-0.3, -0.3, 1.98], [-0.3, 0.3, 1.98], [0.3, 0.3, 1.98], [0.3, -0.3, 1.98]])
        inst.append(Instance("lamp", np.eye(4), [3]))
    sc.camera = Camera(matrix=look_at((0, -3.9, 1.0), (0, 0, 1.0)), lens=35)
    return sc


def thin_wall() -> Scene:
    """A floor split by a thin, tall, long wall at x = 0; a point light on the +x side only.
    An orthographic camera looks straight down, so the wall is edge-on and the image shows the lit
    (+x, right) and the dark (-x, left) floor side by side: the left half must stay exactly black."""
    floor = Mesh(np.array([[-50, -50, 0], [50, -50, 0], [50, 50, 0], [-50, 50, 0]], np.float32), [[0, 1, 2], [0, 2, 3]])
    wall = Mesh(np.array([[0, -500, 0], [0, 500, 0], [0, 500, 100], [0, -500, 100]], np.float32), [[0, 1, 2], [0, 2, 3]])
    # A lit shelf on the bright side whose underside faces the dark side's floor too: only the
    # wall (visibility) keeps its light out of the dark side.
    shelf = Mesh(np.array([[0.05, -50, 3], [0.05, 50, 3], [50, 50, 3], [50, -50, 3]], np.float32), [[0, 1, 2], [0, 2, 3]])
    sc = Scene(meshes={"floor": floor, "wall": wall, "shelf": shelf},
               instances=[Instance("floor", np.eye(4), [0], "floor"), Instance("wall", np.eye(4), [0], "wall"),
                          Instance("shelf", np.eye(4), [0], "shelf")],
               materials=[Material("white", diffuse=(0.8, 0.8, 0.8))])
    sc.lights.append(Light("POINT", (300, 300, 300), translate(1.0, 0, 1.0)))
    cam = np.eye(4)
    cam[:3, 3] = (0.01, 0, 2.0)     # looks down -Z, below the shelf
    sc.camera = Camera(matrix=cam, type="ORTHO", ortho_scale=4.0, clip_start=0.01, clip_end=100)
    return sc


def moving_block_box(frame: int) -> Scene:
    """The Cornell box with its block sliding along x, one step per frame (rigid motion)."""
    sc = cornell_box("area")
    for inst in sc.instances:
        if inst.mesh == "block":
            inst.name = "block"
            inst.matrix = translate(0.08 * (frame - 1), 0, 0)
        else:
            inst.name = inst.mesh
    sc.frame = frame
    return sc


def glossy_box() -> Scene:
    """The Cornell box with a rough-metal block and a glossy (dielectric, roughness 0.3) floor."""
    sc = cornell_box("area")
    sc.materials.append(Material("metal", diffuse=(0, 0, 0), specular=(0.9, 0.7, 0.4), roughness=0.6))
    sc.materials.append(Material("glossy floor", diffuse=(0.6, 0.6, 0.6), specular=(0.04, 0.04, 0.04), roughness=0.3))
    return assign_materials(sc, block=len(sc.materials) - 2, floor=len(sc.materials) - 1)


def assign_materials(sc: Scene, **by_mesh) -> Scene:
    """Give the instances of the named meshes one material each (a Scene.materials index)."""
    for inst in sc.instances:
        if inst.mesh in by_mesh:
            inst.materials = [by_mesh[inst.mesh]]
    return sc


def deforming_block_box(frame: int) -> Scene:
    """The Cornell box whose block *mesh* stretches upwards each frame (same topology, no transform)."""
    sc = cornell_box("area")
    block = sc.meshes["block"]
    p = block.positions.copy()
    p[:, 2] *= 1.0 + 0.1 * (frame - 1)
    sc.meshes["block"] = Mesh(p, block.triangles)
    for inst in sc.instances:
        inst.name = inst.mesh
    sc.frame = frame
    return sc


def panel_before_a_wall() -> Scene:
    """An orange wall lit by a sharp sun, and an emissive panel (black, emission 1) standing 0.3 in
    front of it; an orthographic camera looks straight at both, so many pixels straddle the
    panel's edge (half emitter, half wall)."""
    wall = quad_mesh(4.0)
    panel = quad_mesh(1.3)
    sun = look_at((0.5, 1.0, 2.0), (0, 0, 0))
    cam = look_at((0.0, 0.0, 5.0), (0, 0, 0), up=(0, 1, 0))
    return Scene(meshes={"wall": wall, "panel": panel},
                 instances=[Instance("wall", np.eye(4), [0], "wall"), Instance("panel", translate(0.1, 0.05, 0.3), [1], "panel")],
                 materials=[Material("orange", diffuse=(0.8, 0.4, 0.1)),
                            Material("panel", diffuse=(0, 0, 0), emission=(1.0, 1.0, 1.0))],
                 lights=[Light("SUN", (3.0, 3.0, 3.0), sun)],
                 camera=Camera(matrix=cam, type="ORTHO", ortho_scale=2.0, clip_start=0.1, clip_end=100))


def bump(height, distance=0.05):
    """A Bump node expression (restir_gi_core.nodes) over a height expression."""
    from restir_gi_core import nodes as N
    return N.Bump(height, N.const(1.0), N.const(distance), N.Attribute("normal"))


def sine_height(attribute="object", k=12.0, index=0):
    """sin(k x_index) of a geometric attribute, as a node expression."""
    from restir_gi_core import nodes as N
    zero = N.const((0.0, 0.0, 0.0))
    scaled = N.node("vector_math", N.Attribute(attribute), zero, zero, N.const(k), params=(("operation", "SCALE"),))
    wave = N.node("vector_math", scaled, zero, zero, N.const(1.0), params=(("operation", "SINE"),))
    return N.node("separate_xyz", wave, params=(("index", index),), kind="f")


def moving_bumpy_block_box(frame: int) -> Scene:
    """moving_block_box with a bump-mapped block (the bumps move with it: object coordinates) and
    a glossy floor bumped in world space."""
    sc = moving_block_box(frame)
    sc.materials.append(Material("bumpy block", diffuse=(0.7, 0.7, 0.7), normal=bump(sine_height("object", 14.0, 2))))
    sc.materials.append(Material("bumpy floor", diffuse=(0.6, 0.6, 0.6), specular=(0.04, 0.04, 0.04), roughness=0.4,
                                 normal=bump(sine_height("position", 9.0, 0), 0.08)))
    return assign_materials(sc, block=len(sc.materials) - 2, floor=len(sc.materials) - 1)


def screened_box(frame: int) -> Scene:
    """moving_block_box with two panels: a cut-out between the camera and the block (transparent
    where sin(14 x) > 0, in object space, so the holes move with it, sliding along x each frame),
    and a fixed half-transparent tinted one standing inside the box, which much of the indirect
    light crosses."""
    from restir_gi_core import nodes as N
    sc = moving_block_box(frame)
    holes = N.node("math", sine_height("object", 14.0, 0), N.const(0.0), N.const(0.0),
                   params=(("operation", "GREATER_THAN"),), kind="f")
    sc.materials.append(Material("cut-out", diffuse=(0.6, 0.5, 0.3),
                                 transparency=N.node("combine_xyz", holes, holes, holes)))
    sc.materials.append(Material("tinted", diffuse=(0.2, 0.2, 0.5), transparency=(0.7, 0.5, 0.4)))
    sc.meshes["panel"] = quad_mesh(0.7)
    sc.meshes["sheet"] = quad_mesh(1.6)
    m1 = np.eye(4)
    m1[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]         # facing the camera
    m1[:3, 3] = (-0.3 + 0.05 * (frame - 1), -0.6, 0.7)
    m2 = np.eye(4)
    m2[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]        # facing +-x, between the block and the right wall
    m2[:3, 3] = (0.45, 0.1, 0.85)
    sc.instances += [Instance("panel", m1, [len(sc.materials) - 2], "cut-out"),
                     Instance("sheet", m2, [len(sc.materials) - 1], "tinted")]
    return sc


def glass_box(frame: int = 1) -> Scene:
    """moving_block_box with a smooth glass ball rolling along x in front of the block and a fixed
    frosted block (Principled Transmission, roughness 0.3) by the right wall: specular chains, rough
    refraction and caustics on the floor."""
    from restir_gi_core.closures import Closure
    sc = moving_block_box(frame)
    sc.materials.append(Material("glass", closures=(Closure("glass", params={"ior": 1.5}),)))
    sc.materials.append(Material("frosted", closures=(Closure("principled", params={
        "base_color": (0.9, 0.9, 1.0), "transmission": 1.0, "roughness": 0.3}),)))
    sc.meshes["ball"] = sphere_mesh(3)
    sc.meshes["frosted"] = box_mesh((0.35, 0.2, 0.0), (0.8, 0.65, 0.7), inward=False)
    ball = translate(-0.5 + 0.06 * (frame - 1), -0.5, 0.3)
    ball[:3, :3] *= 0.3
    sc.instances += [Instance("ball", ball, [len(sc.materials) - 2], "ball"),
                     Instance("frosted", np.eye(4), [len(sc.materials) - 1], "frosted")]
    return sc


def moved(sc: Scene, offset) -> Scene:
    """The scene moved by `offset` in world space (every instance, light and the camera), in place."""
    off = np.asarray(offset, np.float64)
    for x in list(sc.instances) + list(sc.lights) + ([sc.camera] if sc.camera is not None else []):
        x.matrix = np.array(x.matrix, np.float64)
        x.matrix[:3, 3] += off
    return sc


def divided_room(offset=(0.0, 0.0, 0.0)) -> Scene:
    """Issue 14's precision scene, moved by `offset` (every object and the camera).

    A 2 m room open at the top and at its +x side (the world is black), split by a 1 cm thick
    divider at x = 0 that stops 1 mm above the floor.  The lit half has a 1 cm emissive sphere of
    strength 2e4 at (0.5, 0.2, 0.3) (the few pixels that see it are mostly noise: a sub-pixel image
    of it) and a sun 3 degrees above the horizon through the open side (grazing light on the
    floor); the other half gets only what passes through the gap or over the divider.  The camera
    looks down on both halves from above the room."""
    box = box_mesh((-1, -1, 0), (1, 1, 2), inward=True)
    room = Mesh(box.positions, np.delete(box.triangles, [2, 3, 8, 9], axis=0))    # no ceiling (z = 2), no +x wall
    divider = box_mesh((-0.005, -1, 0.001), (0.005, 1, 2), inward=False)
    lamp = sphere_mesh(2, smooth=True)
    sc = Scene(meshes={"room": room, "divider": divider, "lamp": lamp},
               instances=[Instance("room", np.eye(4), [0], "room"), Instance("divider", np.eye(4), [0], "divider"),
                          Instance("lamp", translate(0.5, 0.2, 0.3) @ np.diag([0.005, 0.005, 0.005, 1]), [1], "lamp")],
               materials=[Material("white", diffuse=(0.8, 0.8, 0.8)),
                          Material("lamp", diffuse=(0, 0, 0), emission=(2e4, 2e4, 2e4))])
    e = np.radians(3.0)       # the sun shines along its local -Z: from +x, 3 degrees down
    d = np.array([-np.cos(e), 0.0, -np.sin(e)])
    z = -d
    x = np.cross((0.0, 1.0, 0.0), z)
    sun = np.eye(4)
    sun[:3, 0], sun[:3, 1], sun[:3, 2] = x / np.linalg.norm(x), np.cross(z, x / np.linalg.norm(x)), z
    sc.lights.append(Light("SUN", (20, 20, 20), sun, name="grazing sun"))   # (moving a sun changes nothing)
    sc.camera = Camera(matrix=look_at((0, 0, 3.2), (0, 0, 0), up=(0, 1, 0)), lens=18, clip_start=0.1)
    return moved(sc, offset)


def divided_room_means(result, scene, offset=(0.0, 0.0, 0.0)):
    """(whole image, left half, right half) means of a divided_room render without the 5x5 pixels
    around the emitter's image: a sub-pixel image of a 2e4 emitter is all noise (a few camera
    samples hit it)."""
    from restir_gi_core.camera import project
    img = result.passes["Combined"][..., :3].mean(axis=2)
    h, w = img.shape
    lamp = np.array([0.5, 0.2, 0.3]) + np.asarray(offset, float)
    col, row, _ = project(scene.camera, w, h, lamp[None], 1.0)
    keep = np.ones((h, w), bool)
    c, r = int(col[0]), int(row[0])
    keep[max(r - 2, 0):r + 3, max(c - 2, 0):c + 3] = False
    half = w // 2
    return (img[keep].mean(), img[:, :half - 1][keep[:, :half - 1]].mean(),
            img[:, half + 1:][keep[:, half + 1:]].mean())
