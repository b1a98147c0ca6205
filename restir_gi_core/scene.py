"""The scene model: plain numpy arrays and dataclasses, no bpy.

The add-on's exporter (``addon/export.py``) fills a :class:`Scene` from Blender's evaluated depsgraph;
tests build scenes directly (``tests/scenes.py``).  Meshes live in object space and are placed by
:class:`Instance` transforms, so a later frame can compare transforms and vertex positions to derive
motion.  :meth:`Scene.flatten` produces the world-space triangle soup the tracer needs.
"""
from __future__ import annotations

import hashlib
import threading
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from . import geometry as g
from . import nodes


@dataclass
class Mesh:
    """Triangles in object space.

    positions: (V, 3) float32; triangles: (T, 3) int32 vertex indices;
    corner_normals: (T, 3, 3) float32 per-corner normals, or None for flat shading (every face flat);
    smooth: (T,) bool, which faces use corner_normals (Blender marks flat/smooth per face);
    uvs: (T, 3, 2) float32 or None, the active render UV map; uv_maps: every UV map by name, the
    same layout; material_index: (T,) int32 material slot per triangle.
    tangents: UV map name -> ((T, 3, 3) float32 per-corner MikkTSpace tangents, (T, 3) float32
    bitangent signs), for the maps a tangent-space Normal Map reads ('' = the active render map).
    texspace: (location, size) of Blender's texture space (Generated coordinates); None: the
    bounding box, as Blender's automatic texture space.
    """
    positions: np.ndarray
    triangles: np.ndarray
    corner_normals: Optional[np.ndarray] = None
    smooth: Optional[np.ndarray] = None
    uvs: Optional[np.ndarray] = None
    material_index: Optional[np.ndarray] = None
    uv_maps: dict = field(default_factory=dict)
    tangents: dict = field(default_factory=dict)
    texspace: Optional[tuple] = None

    def __post_init__(self):
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float32).reshape(-1, 3)
        self.triangles = np.ascontiguousarray(self.triangles, dtype=np.int32).reshape(-1, 3)
        t = len(self.triangles)
        if self.material_index is None:
            self.material_index = np.zeros(t, np.int32)
        self.material_index = np.asarray(self.material_index, np.int32).reshape(t)
        if self.corner_normals is not None:
            self.corner_normals = np.asarray(self.corner_normals, np.float32).reshape(t, 3, 3)
            if self.smooth is None:
                self.smooth = np.ones(t, bool)
        if self.smooth is not None:
            self.smooth = np.asarray(self.smooth, bool).reshape(t)
        if self.uvs is not None:
            self.uvs = np.asarray(self.uvs, np.float32).reshape(t, 3, 2)
        self.uv_maps = {k: np.asarray(v, np.float32).reshape(t, 3, 2) for k, v in self.uv_maps.items()}
        self.tangents = {k: (np.asarray(tan, np.float32).reshape(t, 3, 3), np.asarray(sign, np.float32).reshape(t, 3))
                         for k, (tan, sign) in self.tangents.items()}

    def digest(self) -> bytes:
        """A hash of everything flattening reads (computed on every call: arrays can be changed in
        place, and the exporter makes new meshes every frame anyway)."""
        h = hashlib.sha256()          # the fastest strong hash here (SHA extensions): 60 MB in 0.05 s
        h.update(repr(None if self.texspace is None else
                      tuple(tuple(float(x) for x in np.ravel(v)) for v in self.texspace)).encode())
        for a in (self.positions, self.triangles, self.material_index, self.corner_normals, self.smooth, self.uvs):
            h.update(b"-" if a is None else memoryview(np.ascontiguousarray(a)).cast("B"))
        for name in sorted(self.uv_maps):
            h.update(name.encode())
            h.update(memoryview(np.ascontiguousarray(self.uv_maps[name])).cast("B"))
        for name in sorted(self.tangents):
            tan, sign = self.tangents[name]
            h.update(name.encode())
            h.update(memoryview(np.ascontiguousarray(tan)).cast("B"))
            h.update(memoryview(np.ascontiguousarray(sign)).cast("B"))
        return h.digest()

    def texture_space(self) -> tuple:
        """(location, size) float64: the texture space, or Blender's automatic one (the bounding
        box's centre and half extents; a flat axis gets size 1, as BKE_mesh_texspace_calc does)."""
        if self.texspace is not None:
            loc, size = self.texspace
            return np.asarray(loc, np.float64), np.asarray(size, np.float64)
        if len(self.positions) == 0:
            return np.zeros(3), np.ones(3)
        lo, hi = self.positions.min(axis=0).astype(np.float64), self.positions.max(axis=0).astype(np.float64)
        size = (hi - lo) / 2
        size = np.where(size == 0, 1.0, np.where(size < 1e-5, 1e-5, size))
        return (lo + hi) / 2, size


@dataclass
class Material:
    """A surface as a weighted set of lobes, evaluated like Cycles' closures.

    diffuse: Lambertian albedo (RGB). specular: Schlick F0 tint of a GGX lobe (RGB, 0 = no lobe).
    roughness: Blender roughness (GGX alpha = roughness^2). emission: emitted radiance (RGB, W/m^2/sr,
    Cycles' ``Emission Color * Strength``). Surfaces are two-sided, as in Cycles.  Any of the four
    may be a nodes.Expr instead of a constant: an input that varies over the surface (textures).
    normal: None (the interpolated normal) or a nodes.Expr of the world-space shading normal (the
    BSDFs' Normal input: Normal Map, Bump).  transparency: the weight of Cycles' Transparent BSDF
    (RGB; Principled Alpha a gives 1 - a, and scales the other inputs by a): light passes straight
    through that fraction of the surface.
    """
    name: str = "Material"
    diffuse: tuple = (0.8, 0.8, 0.8)
    specular: tuple = (0.0, 0.0, 0.0)
    roughness: float = 0.5
    emission: tuple = (0.0, 0.0, 0.0)
    normal: object = None
    transparency: tuple = (0.0, 0.0, 0.0)
    # The material's BSDF closures (closures.Closure), as the exporter reads them from the node tree
    # (diffuse, specular and roughness are then unused); None: a Diffuse of `diffuse` and a Schlick
    # GGX lobe of `specular` / `roughness`.
    closures: Optional[tuple] = None


def material_attributes(m: "Material") -> set:
    """The geometric attributes (nodes.Attribute names) a material's textured inputs read."""
    out = set()
    stack = [getattr(m, k) for k in MATERIAL_INPUTS] + [x for c in (m.closures or ()) for x in c.inputs()]
    while stack:
        e = stack.pop()
        if isinstance(e, nodes.Attribute):
            out.add(e.name)
        elif isinstance(e, nodes.Expr):
            stack.extend(nodes.inputs_of(e))
    return out


MATERIAL_INPUTS = ("diffuse", "specular", "roughness", "emission", "normal", "transparency")


# Cycles' surface for objects without a material (intern/cycles/scene/shader.cpp default surface).
DEFAULT_MATERIAL = Material(name="(default surface)", diffuse=(0.8, 0.8, 0.8))


@dataclass
class Instance:
    """One placement of a mesh. materials maps the mesh's slot index to a Scene.materials index."""
    mesh: str
    matrix: np.ndarray
    materials: list = field(default_factory=list)
    name: str = ""
    persistent_id: tuple = ()

    def __post_init__(self):
        self.matrix = np.asarray(self.matrix, np.float64).reshape(4, 4)


LIGHT_TYPES = ("POINT", "SPOT", "SUN", "AREA")
AREA_SHAPES = ("SQUARE", "RECTANGLE", "DISK", "ELLIPSE")


@dataclass
class Light:
    """A Blender light in Blender's units; :mod:`lights` converts to radiance as Cycles does.

    strength: colour * energy * 2^exposure (W for point/spot/area, W/m^2 for sun).
    matrix: world transform; lights emit along their local -Z (spot axis, sun direction, area normal).
    """
    type: str
    strength: tuple
    matrix: np.ndarray
    radius: float = 0.0          # point / spot: shadow_soft_size
    spot_size: float = np.pi / 4
    spot_blend: float = 0.15
    angle: float = 0.0           # sun: angular diameter (radians)
    shape: str = "SQUARE"        # area
    size: float = 1.0
    size_y: float = 1.0
    spread: float = np.pi
    normalize: bool = True
    visible_camera: bool = False  # Blender's default for light objects
    name: str = ""

    def __post_init__(self):
        if self.type not in LIGHT_TYPES:
            raise ValueError(f"unknown light type {self.type!r}")
        self.matrix = np.asarray(self.matrix, np.float64).reshape(4, 4)
        self.strength = tuple(float(c) for c in self.strength)


@dataclass
class World:
    """Uniform environment radiance (Background Color * Strength; world.color without nodes)."""
    color: tuple = (0.0, 0.0, 0.0)

    @property
    def emits(self) -> bool:
        return max(self.color) > 0.0


@dataclass
class Camera:
    """Blender camera parameters (``bpy.types.Camera``) and the object's world matrix."""
    matrix: np.ndarray = field(default_factory=lambda: np.eye(4))
    type: str = "PERSP"           # PERSP or ORTHO
    lens: float = 50.0            # mm
    sensor_width: float = 36.0    # mm
    sensor_height: float = 24.0
    sensor_fit: str = "AUTO"      # AUTO, HORIZONTAL, VERTICAL
    shift_x: float = 0.0
    shift_y: float = 0.0
    ortho_scale: float = 6.0
    clip_start: float = 0.1
    clip_end: float = 1000.0
    name: str = ""                # the camera object (a change of camera is a cut: history resets)
    # Depth of field as Cycles' camera holds it (blender/camera.cpp): the aperture radius in
    # scene units (0: a pinhole; lens / 1000 / (2 f-stop), or 1 / (2 f-stop) for orthographic),
    # the distance to the plane of focus along the view axis, the blade count (0: a disk; else at
    # least 3), their rotation (radians) and the anamorphic ratio.
    aperture_size: float = 0.0
    focus_distance: float = 10.0
    aperture_blades: int = 0
    aperture_rotation: float = 0.0
    aperture_ratio: float = 1.0

    def __post_init__(self):
        self.matrix = np.asarray(self.matrix, np.float64).reshape(4, 4)


@dataclass
class Scene:
    meshes: dict = field(default_factory=dict)       # name -> Mesh
    instances: list = field(default_factory=list)    # Instance
    materials: list = field(default_factory=list)    # Material
    lights: list = field(default_factory=list)       # Light
    images: list = field(default_factory=list)       # textures.Image, indexed by nodes.ImageTexture
    world: World = field(default_factory=World)
    camera: Optional[Camera] = None
    frame: int = 1
    warnings: list = field(default_factory=list)
    # The world position of this scene's coordinate origin: zero as exported; the camera's
    # neighbourhood once render_space.translated has moved the scene into rendering space.
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    # The instances and lights as exported, before render_space.translated moved them (None: these
    # are they).  The signatures that compare frames hash these, so a new origin is no change.
    world_instances: Optional[list] = None
    world_lights: Optional[list] = None

    def flatten(self) -> "FlatGeometry":
        # NaN and Inf vertices or transforms are expected input here: their triangles are dropped
        # and counted (FlatGeometry.dropped), so numpy's warnings about them would only be noise.
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            return FlatGeometry.from_scene(self)


@dataclass
class FlatGeometry:
    """World-space triangle soup for one frame, with everything the integrator reads per hit.

    Degenerate triangles (zero area, non-finite vertices) are removed here, so neither Embree nor the
    emitter distribution ever sees them; ``dropped`` counts them.
    """
    v0: np.ndarray                # (T, 3) float32 world positions
    v1: np.ndarray
    v2: np.ndarray
    ng: np.ndarray                # (T, 3) float32 unit geometric normal
    area: np.ndarray              # (T,) float64
    corner_normals: np.ndarray    # (T, 3, 3) float32 (flat faces repeat ng)
    smooth: np.ndarray            # (T,) bool
    material: np.ndarray          # (T,) int32 index into the materials table
    instance: np.ndarray          # (T,) int32
    primitive: np.ndarray         # (T,) int32 triangle index within its mesh
    materials: list
    dropped: int = 0
    inst_tri_count: np.ndarray = None   # (I,) triangles each instance had before dropping
    tri_lookup: np.ndarray = None       # (sum counts,) flat index of (instance, primitive), -1 if dropped
    uv: dict = field(default_factory=dict)   # UV map name ('' = each mesh's active one) -> (T, 3, 2) float32
    images: list = field(default_factory=list)
    # What Normal Map and the object-space texture coordinates read, flattened only where a material
    # asks for it: UV map name -> (T, 3, 3) world-space corner tangents and (T, 3) bitangent signs;
    # each instance's object-to-world matrix (I, 4, 4) float64 and texture space (I, 2, 3).
    tangent: dict = field(default_factory=dict)
    tangent_sign: dict = field(default_factory=dict)
    inst_matrix: np.ndarray = None
    inst_texspace: np.ndarray = None
    # The same triangles as an indexed mesh, for the BVH (embreex copies an indexed mesh about twice
    # as fast as a soup): every instance's world vertices (float32, the values v0..v2 hold) and each
    # flat triangle's three indices into them; inst_vertices (I, 2): each instance's range of
    # vertices.  None (histories read from disk or moved): the BVH is built from v0..v2.
    vertices: np.ndarray = None
    indices: np.ndarray = None
    inst_vertices: np.ndarray = None
    # What flattening knows for free: each instance's key digest (None: an empty mesh), equal
    # between frames only where its world triangles and materials are (tracer.StaticGeometryCache,
    # history.scene_signature), and the bounds (2, 3) of every triangle vertex.
    inst_digest: list = None
    bounds: np.ndarray = None
    # Each instance's mesh, material slots and attribute digest without its transform (the scene
    # signature adds the exported transform).
    inst_content: list = None

    def flat_index(self, inst: np.ndarray, prim: np.ndarray) -> np.ndarray:
        """Flat triangle of (instance, primitive) pairs; -1 where it does not exist (or was dropped)."""
        inst = np.asarray(inst, np.int64)
        prim = np.asarray(prim, np.int64)
        out = np.full(len(inst), -1, np.int64)
        ok = (inst >= 0) & (inst < len(self.inst_tri_count))
        ok[ok] &= (prim[ok] >= 0) & (prim[ok] < self.inst_tri_count[inst[ok]])
        off = np.concatenate([[0], np.cumsum(self.inst_tri_count)])
        out[ok] = self.tri_lookup[off[inst[ok]] + prim[ok]]
        return out

    @property
    def count(self) -> int:
        return len(self.v0)

    @classmethod
    def from_scene(cls, scene: Scene, cache: "FlattenCache | None" = None) -> "FlatGeometry":
        """The scene's triangles in world (render) space, one contiguous block per instance.  cache:
        blocks of the previous call to take again where an instance's mesh, transform, material
        slots and flattened attributes are the same (FlattenCache); None builds every block."""
        materials = list(scene.materials) or []
        default_id = None

        def default_material():
            nonlocal default_id
            if default_id is None:
                materials.append(DEFAULT_MATERIAL)
                default_id = len(materials) - 1
            return default_id

        # Only the UV maps some material reads are flattened ('' = each mesh's active map).
        attrs = {a for m in materials for a in material_attributes(m)}
        uv_names = tuple(sorted({a[3:] for a in attrs if a.startswith("uv:")}))
        tan_names = tuple(sorted({a[len("tangent:"):] for a in attrs if a.startswith("tangent:")}))
        blocks, keys, contents = [], [], []
        for inst in scene.instances:
            mesh = scene.meshes[inst.mesh]
            if len(mesh.triangles) == 0:
                blocks.append(None)
                keys.append(None)
                contents.append(None)
                continue
            # Each triangle's material: its slot's; the default surface for a slot the object does
            # not have or one that names no material.
            slots = np.asarray(inst.materials, dtype=np.int64) if inst.materials else np.zeros(0, np.int64)
            slot = mesh.material_index.astype(np.int64)
            usable = (slots >= 0) & (slots < len(scene.materials))
            ok = (slot >= 0) & (slot < len(slots))
            if ok.all() and usable.all():
                resolved = tuple(int(x) for x in slots)
            else:
                resolved = tuple(int(x) if u else -1 for x, u in zip(slots, usable)) + (default_material(),)
            content = hashlib.blake2b(repr((mesh.digest(), resolved, uv_names, tan_names)).encode(),
                                      digest_size=20).digest()
            contents.append(content)
            key = hashlib.blake2b(content + np.asarray(inst.matrix, np.float64).tobytes(), digest_size=20).digest()
            block = cache.get(key) if cache is not None else None
            if block is None:
                table = np.array(resolved, np.int64)
                if len(resolved) > len(slots):          # the last entry is the default surface
                    table = np.where(table < 0, resolved[-1], table)
                    mat = np.full(len(slot), resolved[-1], np.int64)
                else:
                    mat = np.zeros(len(slot), np.int64)
                mat[ok] = table[slot[ok]]
                block = _flatten_instance(mesh, inst.matrix, mat, uv_names, tan_names)
            blocks.append(block)
            keys.append(key)
        counts = np.array([len(scene.meshes[i.mesh].triangles) for i in scene.instances], np.int64)
        inst_matrix = np.array([inst.matrix for inst in scene.instances], np.float64).reshape(-1, 4, 4)
        inst_texspace = np.array([b["texspace"] if b is not None else scene.meshes[inst.mesh].texture_space()
                                  for inst, b in zip(scene.instances, blocks)], np.float64).reshape(-1, 2, 3)
        live = [(ii, b) for ii, b in enumerate(blocks) if b is not None]
        kept = [(ii, b) for ii, b in live if len(b["area"])]      # blocks with triangles left: the bounds

        def cat(name, shape, dtype, sub=None):
            parts = [(b[name] if sub is None else b[name][sub]) for _, b in live]
            return np.concatenate(parts) if parts else np.zeros((0,) + shape, dtype)
        inst = (np.concatenate([np.full(len(b["area"]), ii, np.int32) for ii, b in live]) if live
                else np.zeros(0, np.int32))
        prim = cat("prim", (), np.int32)
        lookup = np.full(int(counts.sum()), -1, np.int64)
        off = np.concatenate([[0], np.cumsum(counts)])
        lookup[off[inst] + prim] = np.arange(len(inst))
        nverts = [len(b["wv"]) if b is not None else 0 for b in blocks]
        vstart = np.concatenate([[0], np.cumsum(nverts)]).astype(np.int64)
        indices = (np.concatenate([b["idx"] + (vstart[ii] - b.get("idx_base", 0)) for ii, b in live]).astype(np.int32)
                   if live
                   else np.zeros((0, 3), np.int32))
        geom = cls(cat("v0", (3,), np.float32), cat("v1", (3,), np.float32), cat("v2", (3,), np.float32),
                   cat("ng", (3,), np.float32), cat("area", (), np.float64), cat("cn", (3, 3), np.float32),
                   cat("sm", (), bool), cat("mat", (), np.int32), inst, prim, materials,
                   int(sum(b["dropped"] for _, b in live)), counts, lookup,
                   {n: cat("uv", (3, 2), np.float32, n) for n in uv_names}, list(scene.images),
                   {n: cat("tan", (3, 3), np.float32, n) for n in tan_names},
                   {n: cat("sign", (3,), np.float32, n) for n in tan_names}, inst_matrix, inst_texspace,
                   cat("wv", (3,), np.float32), indices, np.stack([vstart[:-1], vstart[1:]], axis=1), keys,
                   np.array([np.min([b["lo"] for _, b in kept], axis=0), np.max([b["hi"] for _, b in kept], axis=0)])
                   if kept else None, contents)
        if cache is not None:
            cache.keep(geom, keys, blocks)
        return geom


def _flatten_instance(mesh: Mesh, m: np.ndarray, mat: np.ndarray, uv_names, tan_names) -> dict:
    """One instance's block: world-space float32 triangles (composed in float64, then converted),
    unit face normals, areas, unit corner normals, material indices; degenerate triangles (zero area,
    non-finite vertices) dropped.  A mirroring transform reverses the winding; the face normal stays
    the object's (as Cycles' Ng does), so it agrees with the transformed vertex normals."""
    wv = g.transform_points(m, mesh.positions.astype(np.float64)).astype(np.float32)
    v0, v1, v2 = (np.take(wv, mesh.triangles[:, k], axis=0) for k in range(3))
    mirror = np.linalg.det(m[:3, :3]) < 0
    c = g.cross((v1 - v0).astype(np.float64), (v2 - v0).astype(np.float64))
    if mirror:
        c = -c
    clen = np.sqrt(g.dot(c, c))
    keep = np.isfinite(clen) & (clen > 0)
    for v in (v0, v1, v2):
        keep &= np.isfinite(v[:, 0]) & np.isfinite(v[:, 1]) & np.isfinite(v[:, 2])
    dropped = 0 if keep.all() else int((~keep).sum())
    rows = np.flatnonzero(keep) if dropped else slice(None)
    if dropped:
        v0, v1, v2, c, clen = v0[rows], v1[rows], v2[rows], c[rows], clen[rows]
        wv[~np.isfinite(wv).all(axis=1)] = 0       # referenced only by dropped triangles
    ng = g.scale(c, 1 / clen).astype(np.float32)
    # The bounds of the kept triangles: of the vertices they use (fewer rows than v0..v2).
    used = np.zeros(len(wv), bool)
    used[mesh.triangles[rows].ravel()] = True
    pts = wv if used.all() else wv[used]
    lo = pts.min(axis=0).astype(np.float64) if len(pts) else np.full(3, np.inf)
    hi = pts.max(axis=0).astype(np.float64) if len(pts) else np.full(3, -np.inf)
    if mesh.corner_normals is not None:
        # Normals transform by the inverse transpose (in float32: they are unit vectors); an
        # identity transform leaves them as they are.
        cn = mesh.corner_normals[rows].reshape(-1, 3)
        a = np.asarray(m, np.float64)[:3, :3]
        if not np.array_equal(a, np.eye(3)):
            try:
                nm = np.linalg.inv(a).T
            except np.linalg.LinAlgError:
                nm = a
            cn = g.matmul3(cn, nm.T.astype(np.float32))
        # Corner normals must be unit and finite; bad ones fall back to the face normal (flat).
        cl = np.sqrt(g.dot(cn, cn))
        bad = ~(np.isfinite(cl) & (cl > 1e-12)).reshape(-1, 3).all(axis=1)
        sm = mesh.smooth[rows] & ~bad
        cn = g.scale(cn, (1 / np.where(cl > 0, cl, 1)).astype(np.float32)).reshape(-1, 3, 3)
        flat = np.flatnonzero(~sm)
        if len(flat):
            cn[flat] = ng[flat][:, None, :]
    else:
        sm = np.zeros(len(v0), bool)
        cn = np.repeat(ng[:, None, :], 3, axis=1)
    out = {"v0": v0, "v1": v1, "v2": v2, "ng": ng, "area": 0.5 * clen,
           "cn": np.ascontiguousarray(cn), "sm": sm, "mat": mat[rows].astype(np.int32),
           "prim": np.arange(len(mesh.triangles), dtype=np.int32)[rows], "dropped": dropped, "uv": {}, "tan": {},
           "sign": {}, "wv": wv, "idx": mesh.triangles[rows], "texspace": mesh.texture_space(),
           "lo": lo, "hi": hi}
    for name in uv_names:
        uv = mesh.uvs if name == "" else mesh.uv_maps.get(name)
        out["uv"][name] = (np.ascontiguousarray(uv[rows], np.float32) if uv is not None
                           else np.zeros((len(v0), 3, 2), np.float32))
    for name in tan_names:
        tan, sign = mesh.tangents.get(name, (None, None))
        if tan is None:     # no tangents: Cycles' Normal Map falls back to the interpolated normal
            tan, sign = np.zeros((len(v0), 3, 3), np.float32), np.zeros((len(v0), 3), np.float32)
        else:
            # World-space tangents; a mirroring transform flips the bitangent the world-space cross
            # product gives, so the sign flips with it (Cycles works in object space).
            tan = (tan[rows].reshape(-1, 3).astype(np.float64) @ m[:3, :3].T).reshape(-1, 3, 3).astype(np.float32)
            sign = (sign[rows] * np.float32(-1 if mirror else 1)).astype(np.float32)
        out["tan"][name], out["sign"][name] = tan, sign
    return out


class FlattenCache:
    """The previous frame's instance blocks, so an instance whose mesh (by content digest),
    transform, material slots and flattened attributes did not change is copied instead of
    transformed again.  One entry: the last frame's (its arrays are views into that frame's
    geometry, which the ReSTIR history keeps alive anyway)."""

    def __init__(self):
        self._blocks: dict = {}
        self.lock = threading.Lock()
        self.reused = 0          # instance blocks taken from the previous frame by the last call

    def get(self, key):
        block = self._blocks.get(key)
        if block is not None:
            self.reused += 1
        return block

    def keep(self, geom: FlatGeometry, keys, blocks):
        """Remember this frame's blocks as views into geom (the concatenated arrays)."""
        new, start = {}, 0
        for ii, (key, b) in enumerate(zip(keys, blocks)):
            if b is None:
                continue
            n = len(b["area"])
            sl = slice(start, start + n)
            va, vb = geom.inst_vertices[ii]
            new[key] = {"v0": geom.v0[sl], "v1": geom.v1[sl], "v2": geom.v2[sl], "ng": geom.ng[sl],
                        "area": geom.area[sl], "cn": geom.corner_normals[sl], "sm": geom.smooth[sl],
                        "mat": geom.material[sl], "prim": geom.primitive[sl], "dropped": b["dropped"],
                        "uv": {k: v[sl] for k, v in geom.uv.items()},
                        "tan": {k: v[sl] for k, v in geom.tangent.items()},
                        "sign": {k: v[sl] for k, v in geom.tangent_sign.items()},
                        "wv": geom.vertices[va:vb], "idx": geom.indices[sl], "idx_base": int(va),
                        "texspace": b["texspace"], "lo": b["lo"], "hi": b["hi"]}
            start += n
        self._blocks = new

    def flatten(self, scene: Scene) -> FlatGeometry:
        with self.lock:
            self.reused = 0
            with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
                return FlatGeometry.from_scene(scene, self)

    def clear(self):
        with self.lock:
            self._blocks = {}


FLATTEN_CACHE = FlattenCache()
