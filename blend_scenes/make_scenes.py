"""Regenerate the bundled .blend scenes.  Run with the project's Python (bpy from PyPI):

    .venv/bin/python blend_scenes/make_scenes.py        (or: python3 build.py scenes)

The first four use only Diffuse BSDF and Emission materials; features.blend uses Principled, Glass,
image textures and depth of field.  Cycles renders all of them, as the ground truth.
* cornell_box.blend  - a Cornell box lit by an area light; black world.
* sun_room.blend     - a closed room lit only by a sun through a window: indirect light dominates.
* animation.blend    - the sun room with a moving box and a moving camera, frames 1-8, plus a small
                       emissive panel (mesh light), rendered with ReSTIR GI at 640 x 360 (one
                       reservoir chain per pixel): the default scene of ``build.py render``.
* light_types.blend  - point, spot, disk, rectangle and sun lights on a floor and a wall.
* many_lights.blend  - a hall lit by 56 small ceiling lamps and 8 emissive strips, boxes casting
                       shadows, the camera walking in over frames 1-8.
* features.blend     - what users' scenes call for: image textures (sRGB colour, Non-Color roughness
                       through a Mapping node), a tangent-space normal map, an alpha cut-out, a glass
                       sphere, a sun, an area light, a dim world and depth of field; the camera moves
                       over frames 1-8 (ReSTIR GI, 4 chains, 160 x 90).
"""
import math
import os
import sys

import bpy

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))


def reset():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    try:
        import addon
        addon.register()
    except ValueError:  # already registered in this process
        pass
    sc = bpy.context.scene
    sc.render.engine = "RESTIR_GI"
    sc.render.resolution_percentage = 100
    sc.render.image_settings.media_type = "MULTI_LAYER_IMAGE"
    sc.render.image_settings.file_format = "OPEN_EXR_MULTILAYER"
    sc.render.image_settings.color_depth = "32"
    sc.view_settings.view_transform = "Standard"
    world = bpy.data.worlds.new("World")
    world.color = (0, 0, 0)
    world.use_nodes = True
    bg = world.node_tree.nodes.get("Background")
    bg.inputs["Color"].default_value = (0, 0, 0, 1)
    bg.inputs["Strength"].default_value = 0.0
    sc.world = world
    return sc


def node_material(name, build):
    """A material whose Material Output's Surface is the socket build(node_tree) returns."""
    m = bpy.data.materials.new(name)
    m.use_nodes = True
    nt = m.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(build(nt), out.inputs["Surface"])
    return m


def shader_material(name, node_type, **inputs):
    """A material whose Material Output is fed by one shader node with the given input values."""
    def build(nt):
        node = nt.nodes.new(node_type)
        for socket, value in inputs.items():
            node.inputs[socket].default_value = value
        return node.outputs[0]
    return node_material(name, build)


def diffuse(name, color):
    m = shader_material(name, "ShaderNodeBsdfDiffuse", Color=(*color, 1))
    m.diffuse_color = (*color, 1)
    return m


def emission(name, color, strength):
    return shader_material(name, "ShaderNodeEmission", Color=(*color, 1), Strength=strength)


def mesh_object(name, verts, faces, material, location=(0, 0, 0), rotation=(0, 0, 0)):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.update()
    ob = bpy.data.objects.new(name, me)
    ob.location = location
    ob.rotation_euler = rotation
    ob.data.materials.append(material)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def quad(name, a, b, c, d, material):
    return mesh_object(name, [a, b, c, d], [(0, 1, 2, 3)], material)


def box(name, size, material, location, rotation_z=0.0):
    sx, sy, sz = (s / 2 for s in size)
    v = [(-sx, -sy, -sz), (sx, -sy, -sz), (sx, sy, -sz), (-sx, sy, -sz),
         (-sx, -sy, sz), (sx, -sy, sz), (sx, sy, sz), (-sx, sy, sz)]
    f = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (2, 3, 7, 6), (1, 2, 6, 5), (0, 4, 7, 3)]
    return mesh_object(name, v, f, material, location, (0, 0, rotation_z))


def camera(location, rotation_deg, lens=35.0):
    cd = bpy.data.cameras.new("Camera")
    cd.lens = lens
    cd.clip_start = 0.05
    ob = bpy.data.objects.new("Camera", cd)
    ob.location = location
    ob.rotation_euler = tuple(math.radians(a) for a in rotation_deg)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.scene.camera = ob
    return ob


def set_render(sc, w, h, samples, bounces):
    sc.render.resolution_x, sc.render.resolution_y = w, h
    sc.restir_gi.integrator = "PT"
    sc.restir_gi.samples = samples
    sc.restir_gi.max_bounces = bounces
    sc.cycles.max_bounces = bounces


def cornell_box():
    sc = reset()
    white = diffuse("White", (0.73, 0.73, 0.73))
    red = diffuse("Red", (0.65, 0.05, 0.05))
    green = diffuse("Green", (0.12, 0.45, 0.15))
    quad("Floor", (-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0), white)
    quad("Ceiling", (-1, -1, 2), (-1, 1, 2), (1, 1, 2), (1, -1, 2), white)
    quad("Back", (-1, 1, 0), (1, 1, 0), (1, 1, 2), (-1, 1, 2), white)
    quad("Left", (-1, -1, 0), (-1, 1, 0), (-1, 1, 2), (-1, -1, 2), red)
    quad("Right", (1, -1, 0), (1, -1, 2), (1, 1, 2), (1, 1, 0), green)
    box("TallBlock", (0.55, 0.55, 1.2), white, (-0.35, 0.3, 0.6), math.radians(20))
    box("ShortBlock", (0.55, 0.55, 0.6), white, (0.4, -0.3, 0.3), math.radians(-18))
    ld = bpy.data.lights.new("AreaLight", "AREA")
    ld.shape = "SQUARE"
    ld.size = 0.5
    ld.energy = 40.0
    lo = bpy.data.objects.new("AreaLight", ld)
    lo.location = (0, 0, 1.98)
    sc.collection.objects.link(lo)
    camera((0, -3.9, 1.0), (90, 0, 0), lens=35)
    set_render(sc, 320, 320, 16, 4)
    return sc


def room_with_window(sc, white, floor_mat):
    """A closed 4 x 4 x 2.5 room; the +X wall has a 1.2 x 1.0 window opening."""
    quad("Floor", (-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0), floor_mat)
    quad("Ceiling", (-2, -2, 2.5), (-2, 2, 2.5), (2, 2, 2.5), (2, -2, 2.5), white)
    quad("WallBack", (-2, 2, 0), (2, 2, 0), (2, 2, 2.5), (-2, 2, 2.5), white)
    quad("WallFront", (-2, -2, 0), (-2, -2, 2.5), (2, -2, 2.5), (2, -2, 0), white)
    quad("WallLeft", (-2, -2, 0), (-2, 2, 0), (-2, 2, 2.5), (-2, -2, 2.5), white)
    # +X wall with a window from y in [-0.6, 0.6], z in [1.0, 2.0]
    x = 2
    quad("WallRightA", (x, -2, 0), (x, -2, 2.5), (x, -0.6, 2.5), (x, -0.6, 0), white)
    quad("WallRightB", (x, 0.6, 0), (x, 0.6, 2.5), (x, 2, 2.5), (x, 2, 0), white)
    quad("WallRightC", (x, -0.6, 0), (x, -0.6, 1.0), (x, 0.6, 1.0), (x, 0.6, 0), white)
    quad("WallRightD", (x, -0.6, 2.0), (x, -0.6, 2.5), (x, 0.6, 2.5), (x, 0.6, 2.0), white)
    ld = bpy.data.lights.new("Sun", "SUN")
    ld.energy = 8.0
    ld.angle = math.radians(1.0)
    so = bpy.data.objects.new("Sun", ld)
    # Local -Z (the light direction) becomes (-0.77, -0.13, -0.64): down and towards -X, in through the window.
    so.rotation_euler = (0, math.radians(50), math.radians(10))
    sc.collection.objects.link(so)


def sun_room():
    sc = reset()
    white = diffuse("White", (0.8, 0.8, 0.8))
    floor_mat = diffuse("Floor", (0.7, 0.55, 0.4))
    room_with_window(sc, white, floor_mat)
    box("Box", (0.8, 0.8, 0.8), diffuse("Blue", (0.2, 0.3, 0.7)), (-0.8, 0.6, 0.4), math.radians(25))
    camera((-1.8, -1.8, 1.4), (78, 0, -45), lens=22)
    set_render(sc, 320, 180, 16, 4)
    return sc


def animation():
    sc = sun_room()
    box_ob = bpy.data.objects["Box"]
    lamp = mesh_object("Panel", [(-0.25, 0, 0), (0.25, 0, 0), (0.25, 0, 0.25), (-0.25, 0, 0.25)], [(0, 1, 2, 3)],
                       emission("PanelLight", (1.0, 0.8, 0.6), 6.0), location=(0.5, 1.99, 1.6))
    lamp.rotation_euler = (0, 0, 0)
    sc.frame_start, sc.frame_end = 1, 8
    cam = sc.camera
    for f, (bx, cx) in enumerate(zip((-0.8, -0.6, -0.4, -0.2, 0.0, 0.2, 0.4, 0.6), (-1.8, -1.75, -1.7, -1.65, -1.6, -1.55, -1.5, -1.45)), start=1):
        box_ob.location.x = bx
        box_ob.keyframe_insert("location", frame=f)
        cam.location.x = cx
        cam.keyframe_insert("location", frame=f)
    for ob in (box_ob, cam):
        for fc in ob.animation_data.action.fcurves if hasattr(ob.animation_data.action, "fcurves") else []:
            for kp in fc.keyframe_points:
                kp.interpolation = "LINEAR"
    sc.render.resolution_x, sc.render.resolution_y = 640, 360
    sc.restir_gi.integrator = "RESTIR"
    sc.restir_gi.samples = 1
    sc.frame_set(1)
    return sc


def add_light(sc, name, kind, energy, location, rotation_deg=(0, 0, 0), **props):
    ld = bpy.data.lights.new(name, kind)
    ld.energy = energy
    for k, v in props.items():
        setattr(ld, k, v)
    ob = bpy.data.objects.new(name, ld)
    ob.location = location
    ob.rotation_euler = tuple(math.radians(a) for a in rotation_deg)
    sc.collection.objects.link(ob)
    return ob


def light_types():
    """A floor and a back wall lit by one light of each kind: checks our light units against Cycles."""
    sc = reset()
    white = diffuse("White", (0.8, 0.8, 0.8))
    quad("Floor", (-4, -3, 0), (4, -3, 0), (4, 3, 0), (-4, 3, 0), white)
    quad("Wall", (-4, 3, 0), (4, 3, 0), (4, 3, 3), (-4, 3, 3), white)
    add_light(sc, "Point", "POINT", 60.0, (-2.5, 0.5, 1.2), shadow_soft_size=0.0)
    add_light(sc, "Spot", "SPOT", 300.0, (-0.5, 0.5, 2.2), (20, 0, 0), spot_size=math.radians(50),
              spot_blend=0.4, shadow_soft_size=0.0)
    add_light(sc, "Disk", "AREA", 80.0, (1.5, 1.0, 1.5), (-30, 0, 0), shape="DISK", size=0.6)
    add_light(sc, "Rect", "AREA", 60.0, (3.0, -1.0, 1.0), (0, 40, 0), shape="RECTANGLE", size=0.8, size_y=0.3)
    add_light(sc, "Sun", "SUN", 0.05, (0, 0, 5), (40, 0, 30), angle=math.radians(3))
    camera((0, -6.5, 2.2), (75, 0, 0), lens=28)
    set_render(sc, 320, 180, 16, 2)
    return sc


def many_lights():
    """A low hall lit by 56 small ceiling lamps of different colours and powers and 8 emissive
    strips along the walls, with boxes casting shadows; the camera walks in over frames 1-8.  The
    case where choosing among many lights matters most (ReSTIR DI, light selection)."""
    sc = reset()
    white = diffuse("White", (0.75, 0.75, 0.75))
    grey = diffuse("Grey", (0.45, 0.45, 0.5))
    quad("Floor", (-5, -5, 0), (5, -5, 0), (5, 5, 0), (-5, 5, 0), white)
    quad("Ceiling", (-5, -5, 2.4), (-5, 5, 2.4), (5, 5, 2.4), (5, -5, 2.4), white)
    quad("Back", (-5, 5, 0), (5, 5, 0), (5, 5, 2.4), (-5, 5, 2.4), white)
    quad("Left", (-5, -5, 0), (-5, 5, 0), (-5, 5, 2.4), (-5, -5, 2.4), white)
    quad("Right", (5, -5, 0), (5, -5, 2.4), (5, 5, 2.4), (5, 5, 0), white)
    for k, (x, y) in enumerate(((-2.5, 1.5), (0.5, 2.5), (2.8, 0.5), (-1.0, -0.5), (1.8, -2.0))):
        box(f"Box{k}", (0.6, 0.6, 0.4 + 0.25 * k), grey, (x, y, 0.2 + 0.125 * k), rotation_z=0.3 * k)
    colours = ((1.0, 0.85, 0.7), (0.7, 0.85, 1.0), (1.0, 0.6, 0.5), (0.8, 1.0, 0.7))
    for i in range(7):
        for j in range(8):
            k = i * 8 + j
            add_light(sc, f"Lamp{k:02d}", "AREA", 0.8 + 3.2 * ((k * 37) % 11) / 10.0,
                      (-4.2 + 1.4 * i, -4.2 + 1.2 * j, 2.38), shape="SQUARE", size=0.15, color=colours[k % 4])
    for k in range(8):
        x = -4.4 + 1.25 * k
        side = -4.98 if k % 2 else 4.98
        quad(f"Strip{k}", (side, x, 0.9), (side, x + 0.5, 0.9), (side, x + 0.5, 0.95), (side, x, 0.95),
             emission(f"StripGlow{k}", colours[k % 4], 6.0))
    cam = camera((0.0, -4.6, 1.5), (82, 0, 0), lens=24)
    sc.frame_start, sc.frame_end = 1, 8
    for f in range(1, 9):
        cam.location.y = -4.6 + 0.12 * (f - 1)
        cam.keyframe_insert("location", frame=f)
    set_render(sc, 160, 90, 16, 4)
    sc.restir_gi.integrator = "RESTIR"
    sc.frame_set(1)
    return sc


def packed_image(name, px, colorspace):
    """An 8-bit RGBA image from float pixels (h, w, 4) in 0..1 (stored values), packed into the .blend."""
    import numpy as np
    h, w = px.shape[:2]
    img = bpy.data.images.new(name, w, h, alpha=True)
    img.colorspace_settings.name = colorspace      # before the pixels: a generated image regenerates on change
    img.pixels.foreach_set(np.ascontiguousarray(px, np.float32).ravel())
    img.pack()
    return img


def feature_images():
    """The textures of features.blend, drawn here: a tiled colour pattern (sRGB), a roughness map
    (Non-Color), a tangent-space normal map of round studs (Non-Color) and a leaf cut-out (alpha)."""
    import numpy as np
    y, x = (np.mgrid[0:64, 0:64] + 0.5) / 64
    tiles = ((np.floor(x * 4) + np.floor(y * 4)) % 2)[..., None]
    colour = np.concatenate([tiles * [0.75, 0.35, 0.2] + (1 - tiles) * [0.85, 0.8, 0.6], np.ones((64, 64, 1))], -1)
    rough = 0.15 + 0.7 * (0.5 + 0.5 * np.sin(6 * np.pi * x) * np.cos(4 * np.pi * y))
    roughness = np.stack([rough, rough, rough, np.ones_like(rough)], -1)
    # Studs: a height field h = sqrt(r0^2 - r^2) per cell; its normal in tangent space, encoded 0..1.
    cx, cy = (x * 4) % 1 - 0.5, (y * 4) % 1 - 0.5
    r2 = cx * cx + cy * cy
    inside = r2 < 0.16
    dz = np.sqrt(np.maximum(0.16 - r2, 1e-4))
    nx, ny = np.where(inside, cx / dz, 0) * 0.5, np.where(inside, cy / dz, 0) * 0.5
    n = np.stack([nx, ny, np.ones_like(nx)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    normal = np.concatenate([0.5 + 0.5 * n, np.ones((64, 64, 1))], -1)
    r = np.hypot(x - 0.5, (y - 0.5) * 1.6)
    leaf = ((r < 0.42) & ~((np.abs(x - 0.5) < 0.03) & (y > 0.2))).astype(float)
    cutout = np.stack([0.2 + 0 * x, 0.55 + 0.2 * y, 0.15 + 0 * x, leaf], -1)
    return (packed_image("tiles", colour, "sRGB"), packed_image("roughness", roughness, "Non-Color"),
            packed_image("studs", normal, "Non-Color"), packed_image("leaf", cutout, "sRGB"))


def features():
    """Every effect issue 12 names in one scene: image textures (sRGB colour, Non-Color roughness
    through a Mapping node), a tangent-space normal map, an alpha cut-out, a glass sphere, a sun,
    an area light, a dim world and depth of field; the camera moves over frames 1-8."""
    sc = reset()
    sc.world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.35, 0.45, 0.6, 1)
    sc.world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.15
    tiles, roughness, studs, leaf = feature_images()

    def image_node(nt, img, vector=None):
        t = nt.nodes.new("ShaderNodeTexImage")
        t.image = img
        if vector is not None:
            nt.links.new(vector, t.inputs["Vector"])
        return t

    def floor(nt):
        p = nt.nodes.new("ShaderNodeBsdfPrincipled")
        uv = nt.nodes.new("ShaderNodeTexCoord").outputs["UV"]
        mp = nt.nodes.new("ShaderNodeMapping")
        mp.inputs["Scale"].default_value = (3.0, 3.0, 1.0)
        nt.links.new(uv, mp.inputs["Vector"])
        nt.links.new(image_node(nt, tiles, mp.outputs[0]).outputs["Color"], p.inputs["Base Color"])
        nt.links.new(image_node(nt, roughness, mp.outputs[0]).outputs["Color"], p.inputs["Roughness"])
        return p.outputs[0]

    def studded(nt):
        p = nt.nodes.new("ShaderNodeBsdfPrincipled")
        p.inputs["Base Color"].default_value = (0.3, 0.45, 0.7, 1)
        p.inputs["Roughness"].default_value = 0.45
        nm = nt.nodes.new("ShaderNodeNormalMap")
        nm.space = "TANGENT"
        nt.links.new(image_node(nt, studs).outputs["Color"], nm.inputs["Color"])
        nt.links.new(nm.outputs[0], p.inputs["Normal"])
        return p.outputs[0]

    def cutout(nt):
        p = nt.nodes.new("ShaderNodeBsdfPrincipled")
        t = image_node(nt, leaf)
        nt.links.new(t.outputs["Color"], p.inputs["Base Color"])
        nt.links.new(t.outputs["Alpha"], p.inputs["Alpha"])
        p.inputs["Roughness"].default_value = 0.7
        return p.outputs[0]

    def glass(nt):
        g = nt.nodes.new("ShaderNodeBsdfGlass")
        g.inputs["IOR"].default_value = 1.45
        return g.outputs[0]

    uvs = ((0, 0), (1, 0), (1, 1), (0, 1))

    def uv_quad(name, corners, mat):
        ob = mesh_object(name, corners, [(0, 1, 2, 3)], mat)
        layer = ob.data.uv_layers.new(name="UVMap")
        for loop, co in zip(ob.data.loops, uvs):
            layer.data[loop.index].uv = co
        return ob

    uv_quad("Floor", [(-3, -3, 0), (3, -3, 0), (3, 3, 0), (-3, 3, 0)], node_material("TiledFloor", floor))
    uv_quad("Wall", [(-3, 2, 0), (3, 2, 0), (3, 2, 3), (-3, 2, 3)], node_material("StuddedWall", studded))
    uv_quad("Leaf", [(-1.6, 0.2, 0.05), (-0.4, 0.6, 0.05), (-0.4, 0.6, 1.5), (-1.6, 0.2, 1.5)],
            node_material("Leaf", cutout))
    bpy.ops.mesh.primitive_uv_sphere_add(segments=48, ring_count=24, radius=0.55, location=(0.6, 0.0, 0.55))
    ball = bpy.context.active_object
    ball.name = "GlassBall"
    for poly in ball.data.polygons:
        poly.use_smooth = True
    ball.data.materials.append(node_material("Glass", glass))
    sun = bpy.data.lights.new("Sun", "SUN")
    # A 12-degree sun: its caustic through the glass ball is found by paths that hit the sun after
    # two refractions; a sharper sun makes that a firefly in Cycles and here alike.
    sun.energy, sun.angle = 3.0, math.radians(12.0)
    so = bpy.data.objects.new("Sun", sun)
    so.rotation_euler = (math.radians(45), 0, math.radians(-35))
    sc.collection.objects.link(so)
    add_light(sc, "Area", "AREA", 60.0, (-1.5, -1.0, 2.6), (30, -20, 0), size=1.0)
    cam = camera((0.4, -4.2, 1.3), (80, 0, 4), lens=40)
    cam.data.dof.use_dof = True
    cam.data.dof.focus_distance = 4.1
    cam.data.dof.aperture_fstop = 2.8
    sc.frame_start, sc.frame_end = 1, 8
    for f in range(1, 9):
        cam.location.x = 0.4 - 0.06 * (f - 1)
        cam.keyframe_insert("location", frame=f)
    set_render(sc, 160, 90, 64, 6)
    sc.restir_gi.integrator = "RESTIR"
    sc.restir_gi.samples = 4
    sc.frame_set(1)
    return sc


SCENES = {"cornell_box": cornell_box, "sun_room": sun_room, "animation": animation, "light_types": light_types,
          "features": features, "many_lights": many_lights}


def main(names=None):
    for name in names or SCENES:
        SCENES[name]()
        bpy.context.preferences.filepaths.save_version = 0     # no .blend1 backups (after the factory reset)
        path = os.path.join(HERE, f"{name}.blend")
        bpy.ops.wm.save_as_mainfile(filepath=path, compress=True)
        print("wrote", path)


if __name__ == "__main__":
    main(sys.argv[1:] or None)
