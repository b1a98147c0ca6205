"""Regenerate the bundled .blend scenes.  Run with the project's Python (bpy from PyPI):

    .venv/bin/python blend_scenes/make_scenes.py        (or: python3 build.py scenes)

Every scene uses only Diffuse BSDF and Emission materials, so Cycles can serve as ground truth.
* cornell_box.blend  - a Cornell box lit by an area light; black world.
* sun_room.blend     - a closed room lit only by a sun through a window: indirect light dominates.
* animation.blend    - the sun room with a moving box and a moving camera, frames 1-8, plus a small
                       emissive panel (mesh light), rendered with ReSTIR GI at 640 x 360 (one
                       reservoir chain per pixel): the default scene of ``build.py render``.
* light_types.blend  - point, spot, disk, rectangle and sun lights on a floor and a wall.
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


def shader_material(name, node_type, **inputs):
    """A material whose Material Output is fed by one shader node with the given input values."""
    m = bpy.data.materials.new(name)
    m.use_nodes = True
    nt = m.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    node = nt.nodes.new(node_type)
    for socket, value in inputs.items():
        node.inputs[socket].default_value = value
    nt.links.new(node.outputs[0], out.inputs["Surface"])
    return m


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


SCENES = {"cornell_box": cornell_box, "sun_room": sun_room, "animation": animation, "light_types": light_types}


def main(names=None):
    for name in names or SCENES:
        SCENES[name]()
        bpy.context.preferences.filepaths.save_version = 0     # no .blend1 backups (after the factory reset)
        path = os.path.join(HERE, f"{name}.blend")
        bpy.ops.wm.save_as_mainfile(filepath=path, compress=True)
        print("wrote", path)


if __name__ == "__main__":
    main(sys.argv[1:] or None)
