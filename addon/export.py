"""Evaluated depsgraph -> ``core.Scene`` (meshes, instances, materials, lights, world, camera).

Fast paths: iterate ``depsgraph.object_instances`` once, copy
each instance's matrix on the spot, read meshes with ``foreach_get`` on the attribute API, and key
geometry by the evaluated data pointer (never by object name: Geometry Nodes instances all carry the
instancer's name).  Modifiers are already applied in the evaluated mesh.
"""
from __future__ import annotations

import ctypes

import numpy as np

from ._core import core
from .images import Images
from .materials import convert_material, convert_world, light_strength

GEOMETRY_TYPES = {"MESH", "CURVE", "SURFACE", "FONT", "META"}


class ExportCancelled(Exception):
    pass


def mesh_tangents(me, tris_loops: np.ndarray, names, warnings: list, label: str) -> dict:
    """{UV map name: (per-corner tangents (T, 3, 3), bitangent signs (T, 3))} of an evaluated mesh,
    MikkTSpace as Blender computes it (Mesh.calc_tangents; '' = the active render map), for the maps
    a tangent-space Normal Map reads.  A map the mesh lacks is left out (Cycles then keeps the
    interpolated normal)."""
    out = {}
    layers = {layer.name: layer for layer in me.uv_layers}
    active = next((layer.name for layer in me.uv_layers if layer.active_render), None)
    nl = len(me.loops)
    for name in sorted(names):
        layer_name = active if name == "" else name
        if layer_name not in layers or nl == 0:
            warnings.append(f"{label}: UV map '{name or '(active)'}' of a Normal Map not found (normal not mapped)")
            continue
        try:
            me.calc_tangents(uvmap=layer_name)
        except RuntimeError as e:      # n-gons
            warnings.append(f"{label}: tangents for its Normal Map could not be computed ({e}); "
                            "triangulate its n-gons (normal not mapped)")
            continue
        tan = np.empty(nl * 3, np.float32)
        sign = np.empty(nl, np.float32)
        me.loops.foreach_get("tangent", tan)
        me.loops.foreach_get("bitangent_sign", sign)
        me.free_tangents()
        corners = tris_loops.reshape(-1, 3)
        out[name] = (tan.reshape(-1, 3)[corners], sign[corners])
    return out


def corner_triangles(me) -> np.ndarray:
    """Blender's own triangulation of an evaluated mesh (what Cycles renders): the corner (loop)
    indices of each triangle, (3 n,) int32.  ``loop_triangles.foreach_get`` walks the collection one
    element at a time (0.15 s per million triangles, measured), so the triples are copied in one
    go from Blender's array when the elements' addresses show one contiguous array of int32
    triples (first, second and last element; nothing is read before that is checked)."""
    lt = me.loop_triangles
    n = len(lt)
    if n >= 2:
        p0, p1, last = lt[0].as_pointer(), lt[1].as_pointer(), lt[n - 1].as_pointer()
        stride = p1 - p0
        if p0 and stride in (12, 16) and last - p0 == (n - 1) * stride:
            raw = np.frombuffer((ctypes.c_char * (n * stride)).from_address(p0), np.int32)
            out = raw.reshape(n, stride // 4)[:, :3].copy().ravel()      # a copy: Blender owns raw
            if tuple(out[-3:]) == tuple(lt[n - 1].loops) and tuple(out[:3]) == tuple(lt[0].loops):
                return out
    out = np.empty(n * 3, np.int32)
    lt.foreach_get("loops", out)
    return out


def mesh_to_core(me, tangent_maps=(), warnings=None, label="") -> "core.Mesh":
    """Read an evaluated bpy Mesh into a core Mesh with foreach_get (no per-element Python);
    tangent_maps: the UV maps whose tangents a Normal Map reads."""
    nv = len(me.vertices)
    pos = np.empty(nv * 3, np.float32)
    if nv:
        me.attributes["position"].data.foreach_get("vector", pos)
    tris_loops = corner_triangles(me)
    nl = len(me.loops)
    corner_vert = np.empty(nl, np.int32)
    attr = me.attributes.get(".corner_vert")
    if attr is not None:
        attr.data.foreach_get("value", corner_vert)
    else:
        me.loops.foreach_get("vertex_index", corner_vert)
    tris = corner_vert[tris_loops].reshape(-1, 3)
    nt = len(tris)
    tri_poly = np.empty(nt, np.int32)
    me.loop_triangle_polygons.foreach_get("value", tri_poly)
    mat_attr = me.attributes.get("material_index")
    if mat_attr is not None and mat_attr.domain == "FACE" and len(me.polygons):
        per_poly = np.empty(len(me.polygons), np.int32)
        mat_attr.data.foreach_get("value", per_poly)
        mat_index = per_poly[tri_poly]
    else:
        mat_index = np.zeros(nt, np.int32)
    domain = getattr(me, "normals_domain", "CORNER")
    corner_normals = None
    if domain == "POINT" and nv:
        vn = np.empty(nv * 3, np.float32)
        me.vertex_normals.foreach_get("vector", vn)
        corner_normals = vn.reshape(-1, 3)[tris]
    elif domain == "CORNER" and nl:
        cn = np.empty(nl * 3, np.float32)
        me.corner_normals.foreach_get("vector", cn)
        corner_normals = cn.reshape(-1, 3)[tris_loops.reshape(-1, 3)]
    uvs, uv_maps = None, {}
    if nl:
        for layer in me.uv_layers:
            uv = np.empty(nl * 2, np.float32)
            layer.uv.foreach_get("vector", uv)
            uv_maps[layer.name] = uv.reshape(-1, 2)[tris_loops.reshape(-1, 3)]
            if layer.active_render:     # what a Texture Coordinate node's UV output reads, as in Cycles
                uvs = uv_maps[layer.name]
    tangents = mesh_tangents(me, tris_loops, tangent_maps, warnings if warnings is not None else [], label) \
        if tangent_maps and nt else {}
    texspace = None if getattr(me, "use_auto_texspace", True) else (tuple(me.texspace_location),
                                                                      tuple(me.texspace_size))
    return core.Mesh(pos.reshape(-1, 3), tris, corner_normals=corner_normals, uvs=uvs, material_index=mat_index,
                     uv_maps=uv_maps, tangents=tangents, texspace=texspace)


def camera_to_core(cam_ob) -> "core.Camera":
    cd = cam_ob.data
    if cd.type not in ("PERSP", "ORTHO"):
        raise core.RenderError(f"camera '{cam_ob.name}': {cd.type} cameras are not supported "
                               "(use Perspective or Orthographic)")
    return core.Camera(matrix=np.array(cam_ob.matrix_world), type=cd.type, lens=cd.lens,
                       sensor_width=cd.sensor_width, sensor_height=cd.sensor_height, sensor_fit=cd.sensor_fit,
                       shift_x=cd.shift_x, shift_y=cd.shift_y, ortho_scale=cd.ortho_scale,
                       clip_start=cd.clip_start, clip_end=cd.clip_end, name=cam_ob.name, **depth_of_field(cam_ob))


def depth_of_field(cam_ob) -> dict:
    """The camera's depth of field as Cycles sets it up (blender/camera.cpp blender_camera_from_object
    and blender_camera_focal_distance): aperture radius from the focal length and f-stop, focus from
    the focus object's distance along the view axis when there is one."""
    dof = cam_ob.data.dof
    if not dof.use_dof:
        return {}
    fstop = max(dof.aperture_fstop, 1e-5)
    size = 1.0 / (2.0 * fstop) if cam_ob.data.type == "ORTHO" else cam_ob.data.lens * 1e-3 / (2.0 * fstop)
    focus = dof.focus_distance
    if dof.focus_object is not None:
        target = dof.focus_object.matrix_world.translation
        if dof.focus_object.pose is not None and dof.focus_subtarget:
            bone = dof.focus_object.pose.bones.get(dof.focus_subtarget)
            if bone is not None:
                target = (dof.focus_object.matrix_world @ bone.matrix).translation
        m = cam_ob.matrix_world.normalized()
        view = m.col[2].xyz.normalized()
        focus = abs(view.dot(m.translation - target))
    blades = dof.aperture_blades
    return dict(aperture_size=size, focus_distance=max(focus, 1e-5), aperture_blades=blades if blades >= 3 else 0,
                aperture_rotation=dof.aperture_rotation, aperture_ratio=dof.aperture_ratio)


def unsupported_camera_effects(cam_ob, scene) -> list:
    """Warnings for what a scene asks of the camera that the renderer does not do yet: it renders
    without them (no blur), as if they were off."""
    out = []
    if scene.render.use_motion_blur:
        out.append("motion blur is not supported yet (rendered without it)")
    return out


def light_to_core(ob, matrix) -> tuple:
    ld = ob.data
    warnings = []
    if getattr(ld, "use_temperature", False):
        warnings.append(f"light '{ob.name}': blackbody temperature is not supported (its colour is used)")
    kw = dict(normalize=getattr(ld, "normalize", True), visible_camera=bool(ob.visible_camera), name=ob.name)
    strength = light_strength(ld)
    if ld.type in ("POINT", "SPOT"):
        kw["radius"] = ld.shadow_soft_size
        if ld.type == "SPOT":
            kw.update(spot_size=ld.spot_size, spot_blend=ld.spot_blend)
    elif ld.type == "SUN":
        kw["angle"] = ld.angle
    elif ld.type == "AREA":
        kw.update(shape=ld.shape, size=ld.size, size_y=ld.size_y, spread=getattr(ld, "spread", np.pi))
    return core.Light(ld.type, strength, np.array(matrix), **kw), warnings


def export_scene(depsgraph, camera_override=None, progress=None, should_cancel=None) -> "core.Scene":
    """Build a core Scene from an evaluated depsgraph. Raises ExportCancelled if should_cancel() says so.
    Its arrays are allocated without huge-page advice, as the renderer's are (core.memory)."""
    with core.memory.regular_pages():
        return _export_scene(depsgraph, camera_override, progress, should_cancel)


def _export_scene(depsgraph, camera_override, progress, should_cancel) -> "core.Scene":
    scene = depsgraph.scene
    out = core.Scene(frame=scene.frame_current)
    warnings = []
    mat_ids = {}          # bpy material pointer (0 = none) -> index in out.materials
    mesh_keys = {}        # evaluated data pointer -> mesh key
    mesh_tangents_read = {}   # evaluated data pointer -> the UV maps whose tangents were read
    images = Images(scene.frame_current, warnings)

    def material_id(mat):
        key = mat.as_pointer() if mat is not None else 0
        if key not in mat_ids:
            m, w = convert_material(mat, images)
            warnings.extend(w)
            mat_ids[key] = len(out.materials)
            out.materials.append(m)
        return mat_ids[key]

    n = 0
    for inst in depsgraph.object_instances:
        n += 1
        if should_cancel is not None and n % 256 == 0 and should_cancel():
            raise ExportCancelled()
        ob = inst.object
        if ob.type == "LIGHT":
            light, w = light_to_core(ob, inst.matrix_world)
            out.lights.append(light)
            warnings.extend(w)
            continue
        if ob.type not in GEOMETRY_TYPES:
            continue
        matrix = np.array(inst.matrix_world)
        slots = [material_id(s.material) for s in ob.material_slots] or [material_id(None)]
        tangent_maps = {a[len("tangent:"):] for i in set(slots) for a in core.scene.material_attributes(out.materials[i])
                        if a.startswith("tangent:")}
        if ob.type == "MESH":
            data = ob.data
            key = data.as_pointer()
            # A mesh is read once; again if a later user's materials need tangents it lacks.
            if key not in mesh_keys or not tangent_maps <= mesh_tangents_read[key]:
                mesh_keys.setdefault(key, f"mesh{len(mesh_keys)}:{data.name}")
                mesh_tangents_read[key] = tangent_maps | mesh_tangents_read.get(key, set())
                out.meshes[mesh_keys[key]] = mesh_to_core(data, mesh_tangents_read[key], warnings, f"object '{ob.name}'")
        else:
            key = ("converted", ob.as_pointer(), ob.data.as_pointer() if ob.data else 0)
            if key not in mesh_keys:
                me = ob.to_mesh()
                try:
                    mesh_keys[key] = f"mesh{len(mesh_keys)}:{ob.name}"
                    out.meshes[mesh_keys[key]] = (mesh_to_core(me, tangent_maps, warnings, f"object '{ob.name}'")
                                                  if me is not None else core.Mesh(np.zeros((0, 3)), np.zeros((0, 3))))
                finally:
                    ob.to_mesh_clear()
        out.instances.append(core.Instance(mesh_keys[key], matrix, slots, name=ob.name,
                                           persistent_id=tuple(inst.persistent_id)))
        if progress is not None and n % 256 == 0:
            progress(f"Exporting: {n} objects")

    cam = camera_override or scene.camera
    if cam is not None:
        out.camera = camera_to_core(cam.evaluated_get(depsgraph))
        warnings.extend(unsupported_camera_effects(cam, scene))
    out.images = images.images
    world, w = convert_world(scene.world)
    out.world = world
    warnings.extend(w)
    out.warnings = warnings
    return out
