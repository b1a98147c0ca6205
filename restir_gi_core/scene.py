"""The scene model: plain numpy arrays and dataclasses, no bpy.

The add-on's exporter (``addon/export.py``) fills a :class:`Scene` from Blender's evaluated depsgraph;
tests build scenes directly (``tests/scenes.py``).  Meshes live in object space and are placed by
:class:`Instance` transforms, so a later frame can compare transforms and vertex positions to derive
motion.  :meth:`Scene.flatten` produces the world-space triangle soup the tracer needs.
"""
from __future__ import annotations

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
    def from_scene(cls, scene: Scene) -> "FlatGeometry":
        materials = list(scene.materials) or []
        default_id = None

        def default_material():
            nonlocal default_id
            if default_id is None:
                materials.append(DEFAULT_MATERIAL)
                default_id = len(materials) - 1
            return default_id

        parts = {k: [] for k in ("v", "cn", "sm", "mat", "inst", "prim", "mirror")}
        # Only the UV maps some material reads are flattened ('' = each mesh's active map).
        attrs = {a for m in materials for a in material_attributes(m)}
        uv_names = sorted({a[3:] for a in attrs if a.startswith("uv:")})
        uv_parts = {name: [] for name in uv_names}
        tan_names = sorted({a[len("tangent:"):] for a in attrs if a.startswith("tangent:")})
        tan_parts = {name: [] for name in tan_names}
        sign_parts = {name: [] for name in tan_names}
        for ii, inst in enumerate(scene.instances):
            mesh = scene.meshes[inst.mesh]
            if len(mesh.triangles) == 0:
                continue
            m = inst.matrix
            wp = g.transform_points(m, mesh.positions.astype(np.float64))
            tri = wp[mesh.triangles]                              # (T, 3, 3)
            if mesh.corner_normals is not None:
                cn = g.transform_normals(m, mesh.corner_normals.reshape(-1, 3).astype(np.float64))
                cn = cn.reshape(-1, 3, 3)
                sm = mesh.smooth.copy()
            else:
                cn = np.zeros_like(tri)
                sm = np.zeros(len(tri), bool)
            slots = np.asarray(inst.materials, dtype=np.int64) if inst.materials else np.zeros(0, np.int64)
            slot = mesh.material_index.astype(np.int64)
            mat = np.full(len(tri), -1, np.int64)
            ok = (slot >= 0) & (slot < len(slots))
            mat[ok] = slots[slot[ok]]
            if np.any(mat < 0):
                mat[mat < 0] = default_material()
            parts["v"].append(tri)
            parts["cn"].append(cn)
            parts["sm"].append(sm)
            parts["mat"].append(mat)
            parts["inst"].append(np.full(len(tri), ii, np.int32))
            parts["mirror"].append(np.full(len(tri), np.linalg.det(m[:3, :3]) < 0))
            parts["prim"].append(np.arange(len(tri), dtype=np.int32))
            for name in uv_names:
                uv = mesh.uvs if name == "" else mesh.uv_maps.get(name)
                uv_parts[name].append(uv if uv is not None else np.zeros((len(tri), 3, 2), np.float32))
            for name in tan_names:
                tan, sign = mesh.tangents.get(name, (None, None))
                if tan is None:     # no tangents: Cycles' Normal Map falls back to the interpolated normal
                    tan, sign = np.zeros((len(tri), 3, 3), np.float32), np.zeros((len(tri), 3), np.float32)
                else:
                    # World-space tangents; a mirroring transform flips the bitangent the
                    # world-space cross product gives, so the sign flips with it (Cycles works in
                    # object space).
                    tan = (tan.reshape(-1, 3).astype(np.float64) @ m[:3, :3].T).reshape(-1, 3, 3)
                    sign = sign * np.float32(-1 if np.linalg.det(m[:3, :3]) < 0 else 1)
                tan_parts[name].append(tan)
                sign_parts[name].append(sign)
        counts = np.zeros(len(scene.instances), np.int64)
        for ii, inst in enumerate(scene.instances):
            counts[ii] = len(scene.meshes[inst.mesh].triangles)
        inst_matrix = np.array([inst.matrix for inst in scene.instances], np.float64).reshape(-1, 4, 4)
        inst_texspace = np.array([scene.meshes[inst.mesh].texture_space() for inst in scene.instances],
                                 np.float64).reshape(-1, 2, 3)
        if not parts["v"]:
            e3 = np.zeros((0, 3), np.float32)
            return cls(e3, e3, e3, e3, np.zeros(0), np.zeros((0, 3, 3), np.float32), np.zeros(0, bool),
                       np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros(0, np.int32), materials,
                       0, counts, np.full(int(counts.sum()), -1, np.int64),
                       {name: np.zeros((0, 3, 2), np.float32) for name in uv_names}, list(scene.images),
                       {name: np.zeros((0, 3, 3), np.float32) for name in tan_names},
                       {name: np.zeros((0, 3), np.float32) for name in tan_names}, inst_matrix, inst_texspace)
        tri = np.concatenate(parts["v"])
        cn = np.concatenate(parts["cn"])
        sm = np.concatenate(parts["sm"])
        mat = np.concatenate(parts["mat"]).astype(np.int32)
        inst = np.concatenate(parts["inst"])
        prim = np.concatenate(parts["prim"])

        tri32 = tri.astype(np.float32)
        e1 = (tri32[:, 1] - tri32[:, 0]).astype(np.float64)
        e2 = (tri32[:, 2] - tri32[:, 0]).astype(np.float64)
        c = np.cross(e1, e2)
        # A mirroring transform reverses the winding; the face normal stays the object's (as
        # Cycles' Ng does), so it agrees with the transformed vertex normals.
        c = np.where(np.concatenate(parts["mirror"])[:, None], -c, c)
        clen = np.linalg.norm(c, axis=1)
        with np.errstate(invalid="ignore"):
            keep = np.isfinite(tri32).all(axis=(1, 2)) & np.isfinite(clen) & (clen > 0)
        dropped = int((~keep).sum())
        tri32, c, clen, cn, sm, mat, inst, prim = (a[keep] for a in (tri32, c, clen, cn, sm, mat, inst, prim))
        uv = {name: np.ascontiguousarray(np.concatenate(p)[keep], np.float32) for name, p in uv_parts.items()}
        tangent = {name: np.ascontiguousarray(np.concatenate(p)[keep], np.float32) for name, p in tan_parts.items()}
        tangent_sign = {name: np.ascontiguousarray(np.concatenate(p)[keep], np.float32) for name, p in sign_parts.items()}
        ng = (c / clen[:, None]).astype(np.float32)
        cn = cn.astype(np.float32)
        # Corner normals must be unit and finite; bad ones fall back to the face normal (flat).
        cl = np.linalg.norm(cn, axis=2)
        bad = ~(np.isfinite(cl) & (cl > 1e-12)).all(axis=1)
        sm = sm & ~bad
        with np.errstate(invalid="ignore", divide="ignore"):
            cn = np.where(sm[:, None, None], cn / np.where(cl > 0, cl, 1)[:, :, None], ng[:, None, :])
        cn = cn.astype(np.float32)
        lookup = np.full(int(counts.sum()), -1, np.int64)
        off = np.concatenate([[0], np.cumsum(counts)])
        lookup[off[inst] + prim] = np.arange(len(inst))
        return cls(tri32[:, 0].copy(), tri32[:, 1].copy(), tri32[:, 2].copy(), ng, 0.5 * clen,
                   np.ascontiguousarray(cn), sm, mat, inst, prim, materials, dropped, counts, lookup, uv,
                   list(scene.images), tangent, tangent_sign, inst_matrix, inst_texspace)
