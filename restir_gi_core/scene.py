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
    """
    positions: np.ndarray
    triangles: np.ndarray
    corner_normals: Optional[np.ndarray] = None
    smooth: Optional[np.ndarray] = None
    uvs: Optional[np.ndarray] = None
    material_index: Optional[np.ndarray] = None
    uv_maps: dict = field(default_factory=dict)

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


@dataclass
class Material:
    """A surface as a weighted set of lobes, evaluated like Cycles' closures.

    diffuse: Lambertian albedo (RGB). specular: Schlick F0 tint of a GGX lobe (RGB, 0 = no lobe).
    roughness: Blender roughness (GGX alpha = roughness^2). emission: emitted radiance (RGB, W/m^2/sr,
    Cycles' ``Emission Color * Strength``). Surfaces are two-sided, as in Cycles.  Any of the four
    may be a nodes.Expr instead of a constant: an input that varies over the surface (textures).
    """
    name: str = "Material"
    diffuse: tuple = (0.8, 0.8, 0.8)
    specular: tuple = (0.0, 0.0, 0.0)
    roughness: float = 0.5
    emission: tuple = (0.0, 0.0, 0.0)


def material_attributes(m: "Material") -> set:
    """The geometric attributes (nodes.Attribute names) a material's textured inputs read."""
    out = set()
    stack = [getattr(m, k) for k in MATERIAL_INPUTS]
    while stack:
        e = stack.pop()
        if isinstance(e, nodes.Attribute):
            out.add(e.name)
        elif isinstance(e, nodes.ImageTexture):
            stack.append(e.vector)
        elif isinstance(e, nodes.Node):
            stack.extend(e.args)
    return out


MATERIAL_INPUTS = ("diffuse", "specular", "roughness", "emission")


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

    def flatten(self) -> "FlatGeometry":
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

        parts = {k: [] for k in ("v", "cn", "sm", "mat", "inst", "prim")}
        # Only the UV maps some material reads are flattened ('' = each mesh's active map).
        uv_names = sorted({a[3:] for m in materials for a in material_attributes(m) if a.startswith("uv:")})
        uv_parts = {name: [] for name in uv_names}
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
            parts["prim"].append(np.arange(len(tri), dtype=np.int32))
            for name in uv_names:
                uv = mesh.uvs if name == "" else mesh.uv_maps.get(name)
                uv_parts[name].append(uv if uv is not None else np.zeros((len(tri), 3, 2), np.float32))
        counts = np.zeros(len(scene.instances), np.int64)
        for ii, inst in enumerate(scene.instances):
            counts[ii] = len(scene.meshes[inst.mesh].triangles)
        if not parts["v"]:
            e3 = np.zeros((0, 3), np.float32)
            return cls(e3, e3, e3, e3, np.zeros(0), np.zeros((0, 3, 3), np.float32), np.zeros(0, bool),
                       np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros(0, np.int32), materials,
                       0, counts, np.full(int(counts.sum()), -1, np.int64),
                       {name: np.zeros((0, 3, 2), np.float32) for name in uv_names}, list(scene.images))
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
        clen = np.linalg.norm(c, axis=1)
        with np.errstate(invalid="ignore"):
            keep = np.isfinite(tri32).all(axis=(1, 2)) & np.isfinite(clen) & (clen > 0)
        dropped = int((~keep).sum())
        tri32, c, clen, cn, sm, mat, inst, prim = (a[keep] for a in (tri32, c, clen, cn, sm, mat, inst, prim))
        uv = {name: np.ascontiguousarray(np.concatenate(p)[keep], np.float32) for name, p in uv_parts.items()}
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
                   list(scene.images))
