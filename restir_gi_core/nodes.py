"""Shader-node expressions, evaluated over many shading points at once.

A material input that varies over the surface is an expression tree of the nodes Blender users wire
into it (the add-on's exporter builds it from the node tree, addon/materials.py).  Every node
computes what Cycles' SVM node of the same name computes (Cycles ``kernel/svm/*.h``: ``mix.h``,
``color_util.h``, ``math_util.h``, ``mapping_util.h``, ``ramp_util.h``, ``hsv.h``, ``brightness.h``,
``gamma.h``, ``invert.h``, ``clamp.h``, ``map_range.h``, ``sepcomb_*.h``, ``image.h``), on float32
columns: a float is (N,), a colour or vector (N, 3).  Sockets convert as Cycles converts them:
colour to float by luminance, vector to float by the mean of its components, float to either by
repeating it.

``evaluate(expr, at)`` computes an expression at the points ``at`` describes (:class:`Points`);
shared sub-expressions are computed once per call.  Constant sub-trees are folded when the tree is
built (``fold``), so a material whose inputs are all unlinked stays a constant material.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import procedural, textures

F32 = np.float32
LUMA = (0.2126, 0.7152, 0.0722)   # Cycles' rgb_to_gray with Blender's default (Rec.709) scene space


class Expr:
    """A node output: kind 'f' (float) or 'v' (colour / vector)."""
    kind = "v"


@dataclass(frozen=True, eq=False)
class Const(Expr):
    value: tuple | float

    @property
    def kind(self):
        return "f" if isinstance(self.value, float) else "v"


@dataclass(frozen=True, eq=False)
class Attribute(Expr):
    """A geometric input at the shading point (shading.points provides them):

    'uv:<map>' (z = 0; '' = the active render map), 'position' (world), 'normal' (the interpolated
    shading normal, world), 'generated' (object-space position in the mesh's texture space, 0..1
    over its bounding box), 'object' (object-space position), 'object_normal' (the shading normal in
    object space), and for Normal Map: 'tangent:<map>' (the interpolated MikkTSpace tangent, world,
    not normalised), 'tangent_sign:<map>' (float), 'smooth_normal' (the interpolated normal before
    normalising; the face normal on flat faces), 'normal_matrix' ((N, 3, 3) object-to-world normal
    transform), 'facing' (+1, or -1 where the point is seen from its back: Cycles then flips its
    normals, so 'normal' and the normals the nodes output are on the side it is seen from)."""
    name: str

    @property
    def kind(self):
        return "f" if self.name.startswith("tangent_sign:") or self.name == "facing" else "v"


@dataclass(frozen=True, eq=False)
class ImageTexture(Expr):
    image: int                 # index into Scene.images
    vector: Expr
    interpolation: str = "Linear"
    extension: str = "REPEAT"
    output: str = "color"      # 'color' or 'alpha'
    unassociate: bool = False  # the node's Alpha output is linked (Cycles then unassociates the colour)

    @property
    def kind(self):
        return "f" if self.output == "alpha" else "v"


@dataclass(frozen=True, eq=False)
class Bump(Expr):
    """The Bump node (Cycles svm_node_set_bump): the shading normal tilted by the surface gradient
    of `height`, which is evaluated at the point and at two points a small step away on the surface
    (Points.shifted), as Cycles evaluates it at offsets of its ray differentials."""
    height: Expr
    strength: Expr
    distance: Expr
    normal: Expr
    invert: bool = False


@dataclass(frozen=True, eq=False)
class Node(Expr):
    """Any other node: op names the computation (a key of OPS), args its input expressions, params
    its settings."""
    op: str
    args: tuple
    params: tuple = ()
    out_kind: str = "v"

    @property
    def kind(self):
        return self.out_kind


def const(value) -> Const:
    if isinstance(value, (int, float, np.floating)):
        return Const(float(value))
    return Const(tuple(float(x) for x in value)[:3])


def inputs_of(e: Expr) -> tuple:
    """The expressions e reads."""
    if isinstance(e, ImageTexture):
        return (e.vector,)
    if isinstance(e, Bump):
        return (e.height, e.strength, e.distance, e.normal)
    if isinstance(e, Node):
        return e.args
    return ()


def fold(e: Expr) -> Expr:
    """e, or its constant value when every input is constant (evaluated once, on one point)."""
    if isinstance(e, Node) and all(isinstance(a, Const) for a in e.args):
        v = evaluate(e, Points(1, {}))
        return const(float(v[0]) if e.kind == "f" else v[0])
    return e


def node(op: str, *args, params=(), kind="v") -> Expr:
    return fold(Node(op, tuple(args), tuple(params), kind))


# -- evaluation ------------------------------------------------------------------------------------
@dataclass
class Points:
    """The shading points an evaluation runs over: how many, and their geometric inputs (Attribute
    names -> (N, 3) float32 or a function producing it), and the scene's images."""
    n: int
    attributes: dict
    images: list = field(default_factory=list)
    # For Bump: shifted(k) -> the Points a step along the surface (k = 0: dPdx, 1: dPdy), with the
    # same normal; the steps themselves are the attributes 'dPdx' and 'dPdy'.
    shifted: Callable | None = None

    def attribute(self, name: str) -> np.ndarray:
        a = self.attributes.get(name)
        if a is None:
            return np.zeros((self.n, 3), F32)
        if callable(a):
            a = self.attributes[name] = a()
        return a


def as_float(x: np.ndarray) -> np.ndarray:
    if x.ndim == 1:
        return x
    return (x @ np.array(LUMA, F32)).astype(F32) if x.shape[1] == 3 else x[:, 0]


def as_vector(x: np.ndarray) -> np.ndarray:
    return np.repeat(x[:, None], 3, axis=1) if x.ndim == 1 else x


def evaluate(e: Expr, at: Points, cache: dict | None = None) -> np.ndarray:
    """(N,) or (N, 3) float32 value of e at the points."""
    cache = {} if cache is None else cache
    key = id(e)
    if key in cache:
        return cache[key]
    if isinstance(e, Const):
        v = e.value
        out = np.full(at.n, v, F32) if isinstance(v, float) else np.tile(np.asarray(v, F32), (at.n, 1))
    elif isinstance(e, Attribute):
        out = at.attribute(e.name)
    elif isinstance(e, ImageTexture):
        vec = as_vector(evaluate(e.vector, at, cache))
        rgba = textures.lookup(at.images[e.image], vec[:, 0], vec[:, 1], e.interpolation, e.extension, e.unassociate)
        out = rgba[:, 3].copy() if e.output == "alpha" else np.ascontiguousarray(rgba[:, :3])
    elif isinstance(e, Bump):
        out = _bump(e, at, cache)
    else:
        args = [evaluate(a, at, cache) for a in e.args]
        out = OPS[e.op](args, dict(e.params))
    out = np.asarray(out, F32)
    if out.ndim < 3:      # (N, 3, 3) matrices (normal_matrix) pass as they are
        out = as_float(out) if e.kind == "f" else as_vector(out)
    cache[key] = out
    return out


def _bump(e: Bump, at: Points, cache: dict) -> np.ndarray:
    """Cycles' svm_node_set_bump with its default filter width: the finite-difference surface
    gradient of the height over the steps dPdx, dPdy (any small steps give the same normal for a
    height that is smooth at their scale: the filter width cancels out)."""
    n_in = _normalize(as_vector(evaluate(e.normal, at, cache)))
    h_c = as_float(evaluate(e.height, at, cache))
    if at.shifted is None:
        return n_in
    h_x = as_float(evaluate(e.height, at.shifted(0), {}))
    h_y = as_float(evaluate(e.height, at.shifted(1), {}))
    dx, dy = at.attribute("dPdx"), at.attribute("dPdy")
    rx, ry = np.cross(dy, n_in), np.cross(n_in, dx)
    det = (dx * rx).sum(axis=1)
    grad = (h_x - h_c)[:, None] * rx + (h_y - h_c)[:, None] * ry
    scale = as_float(evaluate(e.distance, at, cache)) * F32(-1 if e.invert else 1)
    strength = np.maximum(as_float(evaluate(e.strength, at, cache)), 0)
    # The filter width (Cycles: 0.1 of the differential) multiplies det and the height differences alike.
    out = _normalize(np.abs(det)[:, None] * n_in - (scale * np.sign(det))[:, None] * grad)
    zero = ~(np.abs(out).sum(axis=1) > 0)
    mixed = _normalize(strength[:, None] * out + (1 - strength)[:, None] * n_in)
    return np.where(zero[:, None], n_in, mixed)


def _f(x):
    return as_float(x)


def _v(x):
    return as_vector(x)


def _safe_div(a, b):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(b != 0, a / np.where(b != 0, b, 1), 0).astype(F32)


def _lerp(a, b, t):
    return (1 - t) * a + t * b


# -- colour ----------------------------------------------------------------------------------------
def rgb_to_hsv(c: np.ndarray) -> np.ndarray:
    r, g, b = c[:, 0], c[:, 1], c[:, 2]
    cmax = np.maximum(np.maximum(r, g), b)
    cmin = np.minimum(np.minimum(r, g), b)
    delta = cmax - cmin
    s = _safe_div(delta, cmax) * (cmax != 0)
    cr, cg, cb = (_safe_div(cmax - x, delta) for x in (r, g, b))
    h = np.where(r == cmax, cb - cg, np.where(g == cmax, 2 + cr - cb, 4 + cg - cr)) / F32(6)
    h = np.where(h < 0, h + 1, h)
    h = np.where(s != 0, h, 0)
    return np.stack([h, s, cmax], axis=1).astype(F32)


def hsv_to_rgb(hsv: np.ndarray) -> np.ndarray:
    h, s, v = hsv[:, 0], hsv[:, 1], hsv[:, 2]
    h6 = np.where(h == 1, 0, h) * 6
    i = np.floor(h6)
    f = h6 - i
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    i = i.astype(np.int64)
    r = np.choose(np.clip(i, 0, 5), [v, q, p, p, t, v])
    g = np.choose(np.clip(i, 0, 5), [t, v, v, q, p, p])
    b = np.choose(np.clip(i, 0, 5), [p, p, t, v, v, q])
    rgb = np.stack([r, g, b], axis=1)
    grey = np.stack([v, v, v], axis=1)
    return np.where((s != 0)[:, None], rgb, grey).astype(F32)


def _mix_color(blend: str, t, a, b):
    t1 = t[:, None]
    if blend == "MIX":
        return _lerp(a, b, t1)
    if blend == "ADD":
        return _lerp(a, a + b, t1)
    if blend == "MULTIPLY":
        return _lerp(a, a * b, t1)
    if blend == "SCREEN":
        return 1 - ((1 - t1) + t1 * (1 - b)) * (1 - a)
    if blend == "OVERLAY":
        return np.where(a < 0.5, a * ((1 - t1) + 2 * t1 * b), 1 - ((1 - t1) + 2 * t1 * (1 - b)) * (1 - a))
    if blend == "SUBTRACT":
        return _lerp(a, a - b, t1)
    if blend == "DIVIDE":
        return np.where(b != 0, (1 - t1) * a + t1 * _safe_div(a, b), a)
    if blend == "DIFFERENCE":
        return _lerp(a, np.abs(a - b), t1)
    if blend == "EXCLUSION":
        return np.maximum(_lerp(a, a + b - 2 * a * b, t1), 0)
    if blend == "DARKEN":
        return _lerp(a, np.minimum(a, b), t1)
    if blend == "LIGHTEN":
        return _lerp(a, np.maximum(a, b), t1)
    if blend == "DODGE":
        tmp = 1 - t1 * b
        return np.where(a == 0, a, np.where(tmp <= 0, 1, np.minimum(_safe_div(a, tmp), 1)))
    if blend == "BURN":
        tmp = (1 - t1) + t1 * b
        q = 1 - _safe_div(1 - a, tmp)
        return np.where(tmp <= 0, 0, np.clip(q, 0, 1))
    if blend == "SOFT_LIGHT":
        scr = 1 - (1 - b) * (1 - a)
        return (1 - t1) * a + t1 * ((1 - a) * b * a + a * scr)
    if blend == "LINEAR_LIGHT":
        return a + t1 * (2 * b - 1)
    ha, hb = rgb_to_hsv(a), rgb_to_hsv(b)
    if blend == "HUE":
        tmp = hsv_to_rgb(np.stack([hb[:, 0], ha[:, 1], ha[:, 2]], axis=1))
        return np.where((hb[:, 1] != 0)[:, None], _lerp(a, tmp, t1), a)
    if blend == "SATURATION":
        out = hsv_to_rgb(np.stack([ha[:, 0], (1 - t) * ha[:, 1] + t * hb[:, 1], ha[:, 2]], axis=1))
        return np.where((ha[:, 1] != 0)[:, None], out, a)
    if blend == "VALUE":
        return hsv_to_rgb(np.stack([ha[:, 0], ha[:, 1], (1 - t) * ha[:, 2] + t * hb[:, 2]], axis=1))
    if blend == "COLOR":
        tmp = hsv_to_rgb(np.stack([hb[:, 0], hb[:, 1], ha[:, 2]], axis=1))
        return np.where((hb[:, 1] != 0)[:, None], _lerp(a, tmp, t1), a)
    raise ValueError(f"unknown blend type {blend}")


BLEND_TYPES = ("MIX", "ADD", "MULTIPLY", "SCREEN", "OVERLAY", "SUBTRACT", "DIVIDE", "DIFFERENCE", "EXCLUSION",
               "DARKEN", "LIGHTEN", "DODGE", "BURN", "SOFT_LIGHT", "LINEAR_LIGHT", "HUE", "SATURATION", "VALUE",
               "COLOR")


def _op_mix_color(args, p):
    t, a, b = _f(args[0]), _v(args[1]), _v(args[2])
    if p.get("clamp_factor", True):
        t = np.clip(t, 0, 1)
    out = _mix_color(p.get("blend", "MIX"), t, a, b)
    return np.clip(out, 0, 1) if p.get("clamp_result", False) else out


def _op_mix_float(args, p):
    t, a, b = _f(args[0]), _f(args[1]), _f(args[2])
    if p.get("clamp_factor", True):
        t = np.clip(t, 0, 1)
    return a * (1 - t) + b * t


def _op_mix_vector(args, p):
    t, a, b = args[0], _v(args[1]), _v(args[2])
    t = _v(t) if p.get("non_uniform", False) else _f(t)[:, None]
    if p.get("clamp_factor", True):
        t = np.clip(t, 0, 1)
    return a * (1 - t) + b * t


# -- math ------------------------------------------------------------------------------------------
def _safe_pow(a, b):
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        out = np.where((a < 0) & (b != np.floor(b)), 0, np.power(a, b))
    return np.where(np.isfinite(out), out, 0)


def _safe_log(a, b):
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where((a <= 0) | (b <= 0), 0, np.log(np.where(a > 0, a, 1)) / np.log(np.where(b > 0, b, 2)))
    return np.where(np.isfinite(out), out, 0)


def _safe_mod(a, b):
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(b != 0, np.fmod(a, np.where(b != 0, b, 1)), 0)


def _floored_mod(a, b):
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(b != 0, a - np.floor(_safe_div(a, b)) * b, 0)


def _wrap(a, b, c):
    r = b - c
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(r != 0, a - r * np.floor((a - c) / np.where(r != 0, r, 1)), c)


def _pingpong(a, b):
    with np.errstate(invalid="ignore", divide="ignore"):
        x = (a - b) / np.where(b != 0, b * 2, 1)
        return np.where(b != 0, np.abs((x - np.floor(x)) * b * 2 - b), 0)


def _smoothmin(a, b, c):
    with np.errstate(invalid="ignore", divide="ignore"):
        h = np.maximum(c - np.abs(a - b), 0) / np.where(c != 0, c, 1)
        return np.where(c != 0, np.minimum(a, b) - h * h * h * c * (1 / 6), np.minimum(a, b))


MATH = {
    "ADD": lambda a, b, c: a + b, "SUBTRACT": lambda a, b, c: a - b, "MULTIPLY": lambda a, b, c: a * b,
    "DIVIDE": lambda a, b, c: _safe_div(a, b), "POWER": lambda a, b, c: _safe_pow(a, b),
    "LOGARITHM": lambda a, b, c: _safe_log(a, b),
    "SQRT": lambda a, b, c: np.sqrt(np.maximum(a, 0)),
    "INVERSE_SQRT": lambda a, b, c: _safe_div(1, np.sqrt(np.maximum(a, 0))),
    "ABSOLUTE": lambda a, b, c: np.abs(a), "RADIANS": lambda a, b, c: a * F32(np.pi / 180),
    "DEGREES": lambda a, b, c: a * F32(180 / np.pi), "MINIMUM": lambda a, b, c: np.minimum(a, b),
    "MAXIMUM": lambda a, b, c: np.maximum(a, b), "LESS_THAN": lambda a, b, c: (a < b).astype(F32),
    "GREATER_THAN": lambda a, b, c: (a > b).astype(F32), "ROUND": lambda a, b, c: np.floor(a + 0.5),
    "FLOOR": lambda a, b, c: np.floor(a), "CEIL": lambda a, b, c: np.ceil(a),
    "FRACT": lambda a, b, c: a - np.floor(a), "MODULO": lambda a, b, c: _safe_mod(a, b),
    "FLOORED_MODULO": lambda a, b, c: _floored_mod(a, b),
    "TRUNC": lambda a, b, c: np.where(a >= 0, np.floor(a), np.ceil(a)),
    "SNAP": lambda a, b, c: np.floor(_safe_div(a, b)) * b, "WRAP": lambda a, b, c: _wrap(a, b, c),
    "PINGPONG": lambda a, b, c: _pingpong(a, b), "SINE": lambda a, b, c: np.sin(a),
    "COSINE": lambda a, b, c: np.cos(a), "TANGENT": lambda a, b, c: np.tan(a),
    "SINH": lambda a, b, c: np.sinh(a), "COSH": lambda a, b, c: np.cosh(a), "TANH": lambda a, b, c: np.tanh(a),
    "ARCSINE": lambda a, b, c: np.arcsin(np.clip(a, -1, 1)), "ARCCOSINE": lambda a, b, c: np.arccos(np.clip(a, -1, 1)),
    "ARCTANGENT": lambda a, b, c: np.arctan(a), "ARCTAN2": lambda a, b, c: np.arctan2(a, b),
    "SIGN": lambda a, b, c: np.sign(a), "EXPONENT": lambda a, b, c: np.exp(a),
    "COMPARE": lambda a, b, c: ((a == b) | (np.abs(a - b) <= np.maximum(c, np.finfo(F32).eps))).astype(F32),
    "MULTIPLY_ADD": lambda a, b, c: a * b + c, "SMOOTH_MIN": lambda a, b, c: _smoothmin(a, b, c),
    "SMOOTH_MAX": lambda a, b, c: -_smoothmin(-a, -b, c),
}


def _op_math(args, p):
    a, b, c = (_f(x) for x in args)
    with np.errstate(all="ignore"):
        out = MATH[p["operation"]](a, b, c)
    out = np.asarray(out, F32)
    return np.clip(out, 0, 1) if p.get("clamp", False) else out


def _normalize(v):
    n = np.sqrt((v * v).sum(axis=1))
    return _safe_div(v, n[:, None])


def _op_vector_math(args, p):
    a, b, c, s = _v(args[0]), _v(args[1]), _v(args[2]), _f(args[3])
    op = p["operation"]
    with np.errstate(all="ignore"):
        if op == "DOT_PRODUCT":
            return (a * b).sum(axis=1)
        if op == "DISTANCE":
            return np.sqrt(((a - b) ** 2).sum(axis=1))
        if op == "LENGTH":
            return np.sqrt((a * a).sum(axis=1))
        vec = {
            "ADD": lambda: a + b, "SUBTRACT": lambda: a - b, "MULTIPLY": lambda: a * b,
            "DIVIDE": lambda: _safe_div(a, b), "CROSS_PRODUCT": lambda: np.cross(a, b),
            "PROJECT": lambda: b * _safe_div((a * b).sum(axis=1), (b * b).sum(axis=1))[:, None],
            "REFLECT": lambda: a - 2 * (a * _normalize(b)).sum(axis=1)[:, None] * _normalize(b),
            "FACEFORWARD": lambda: np.where(((c * b).sum(axis=1) < 0)[:, None], a, -a),
            "MULTIPLY_ADD": lambda: a * b + c, "SCALE": lambda: a * s[:, None], "NORMALIZE": lambda: _normalize(a),
            "SNAP": lambda: np.floor(_safe_div(a, b)) * b, "FLOOR": lambda: np.floor(a), "CEIL": lambda: np.ceil(a),
            "MODULO": lambda: _safe_mod(a, b), "WRAP": lambda: _wrap(a, b, c), "FRACTION": lambda: a - np.floor(a),
            "ABSOLUTE": lambda: np.abs(a), "POWER": lambda: _safe_pow(a, b), "SIGN": lambda: np.sign(a),
            "MINIMUM": lambda: np.minimum(a, b), "MAXIMUM": lambda: np.maximum(a, b), "SINE": lambda: np.sin(a),
            "COSINE": lambda: np.cos(a), "TANGENT": lambda: np.tan(a),
        }[op]
        return vec()


def _euler_matrix(r):
    """Cycles' euler_to_transform (XYZ order) for (N, 3) angles: (N, 3, 3)."""
    cx, cy, cz = np.cos(r[:, 0]), np.cos(r[:, 1]), np.cos(r[:, 2])
    sx, sy, sz = np.sin(r[:, 0]), np.sin(r[:, 1]), np.sin(r[:, 2])
    m = np.empty((len(r), 3, 3), F32)
    m[:, 0, 0], m[:, 0, 1], m[:, 0, 2] = cy * cz, sy * sx * cz - cx * sz, sy * cx * cz + sx * sz
    m[:, 1, 0], m[:, 1, 1], m[:, 1, 2] = cy * sz, sy * sx * sz + cx * cz, sy * cx * sz - sx * cz
    m[:, 2, 0], m[:, 2, 1], m[:, 2, 2] = -sy, cy * sx, cy * cx
    return m


def _op_mapping(args, p):
    v, loc, rot, scale = (_v(a) for a in args)
    m = _euler_matrix(rot)
    kind = p.get("type", "POINT")
    if kind == "POINT":
        return np.einsum("nij,nj->ni", m, v * scale) + loc
    if kind == "TEXTURE":
        return _safe_div(np.einsum("nji,nj->ni", m, v - loc), scale)
    if kind == "VECTOR":
        return np.einsum("nij,nj->ni", m, v * scale)
    return _normalize(np.einsum("nij,nj->ni", m, _safe_div(v, scale)))      # NORMAL


def _op_invert(args, p):
    fac, col = _f(args[0])[:, None], _v(args[1])
    return fac * (1 - col) + (1 - fac) * col


def _op_gamma(args, p):
    col, gamma = _v(args[0]), _f(args[1])[:, None]
    with np.errstate(invalid="ignore"):
        out = np.where(col > 0, np.power(np.maximum(col, 0), gamma), col)
    return np.where(gamma == 0, 1, out)


def _op_bright_contrast(args, p):
    col, bright, contrast = _v(args[0]), _f(args[1])[:, None], _f(args[2])[:, None]
    return np.maximum((1 + contrast) * col + (bright - contrast * 0.5), 0)


def _op_hsv(args, p):
    hue, sat, val, fac, col = _f(args[0]), _f(args[1]), _f(args[2]), _f(args[3])[:, None], _v(args[4])
    hsv = rgb_to_hsv(col)
    h = hsv[:, 0] + hue + 0.5
    hsv = np.stack([h - np.floor(h), np.clip(hsv[:, 1] * sat, 0, 1), hsv[:, 2] * val], axis=1)
    out = fac * hsv_to_rgb(hsv) + (1 - fac) * col
    return np.maximum(out, 0)


def _op_ramp(args, p):
    """Cycles' rgb_ramp_lookup over the 256-entry table Blender's color_ramp.evaluate fills."""
    table = np.asarray(p["table"], F32)          # (256, 4)
    f = _f(args[0])
    size = len(table)
    x = np.clip(np.nan_to_num(f), 0, 1) * (size - 1)
    i = np.clip(x.astype(np.int64), 0, size - 1)
    t = (x - i)[:, None]
    out = table[i]
    if p.get("interpolate", True):
        nxt = table[np.minimum(i + 1, size - 1)]
        out = np.where(t > 0, (1 - t) * out + t * nxt, out)
    return out[:, 3] if p.get("output") == "alpha" else out[:, :3]


def _op_separate_xyz(args, p):
    return _v(args[0])[:, p["index"]]


def _op_combine_xyz(args, p):
    return np.stack([_f(a) for a in args], axis=1)


def _hsl_to_rgb(hsl):
    h, s, l = hsl[:, 0], hsl[:, 1], hsl[:, 2]
    nr = np.abs(h * 6 - 3) - 1
    ng = 2 - np.abs(h * 6 - 2)
    nb = 2 - np.abs(h * 6 - 4)
    c = (1 - np.abs(2 * l - 1)) * s
    return (np.stack([np.clip(nr, 0, 1), np.clip(ng, 0, 1), np.clip(nb, 0, 1)], axis=1) - 0.5) * c[:, None] + l[:, None]


def _rgb_to_hsl(rgb):
    cmax = rgb.max(axis=1)
    cmin = rgb.min(axis=1)
    l = (cmax + cmin) / 2
    d = cmax - cmin
    s = np.where(d == 0, 0, _safe_div(d, np.where(l > 0.5, 2 - cmax - cmin, cmax + cmin)))
    h = rgb_to_hsv(rgb)[:, 0]
    return np.stack([np.where(d == 0, 0, h), s, l], axis=1)


def _op_separate_color(args, p):
    col = _v(args[0])
    mode = p.get("mode", "RGB")
    col = rgb_to_hsv(col) if mode == "HSV" else _rgb_to_hsl(col) if mode == "HSL" else col
    return col[:, p["index"]]


def _op_combine_color(args, p):
    col = np.stack([_f(a) for a in args], axis=1)
    mode = p.get("mode", "RGB")
    return hsv_to_rgb(col) if mode == "HSV" else _hsl_to_rgb(col) if mode == "HSL" else col


def _op_clamp(args, p):
    v, lo, hi = (_f(a) for a in args)
    if p.get("type", "MINMAX") == "RANGE":
        lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    return np.minimum(np.maximum(v, lo), hi)


def _smoothstep(e0, e1, x):
    t = np.clip(_safe_div(x - e0, e1 - e0), 0, 1)
    return t * t * (3 - 2 * t)


def _op_map_range(args, p):
    v, fmin, fmax, tmin, tmax, steps = (_f(a) for a in args)
    kind = p.get("type", "LINEAR")
    with np.errstate(all="ignore"):
        if kind == "STEPPED":
            f = _safe_div(v - fmin, fmax - fmin)
            f = np.where(steps > 0, np.floor(f * (steps + 1)) / np.where(steps > 0, steps, 1), 0)
        elif kind in ("SMOOTHSTEP", "SMOOTHERSTEP"):
            lo, hi = np.minimum(fmin, fmax), np.maximum(fmin, fmax)
            t = np.clip(_safe_div(v - lo, hi - lo), 0, 1)
            sm = t * t * (3 - 2 * t) if kind == "SMOOTHSTEP" else t * t * t * (t * (t * 6 - 15) + 10)
            f = np.where(fmin > fmax, 1 - sm, sm)
        else:
            f = _safe_div(v - fmin, fmax - fmin)
        out = np.where(fmax != fmin, tmin + f * (tmax - tmin), 0)
    if p.get("clamp", True) and kind in ("LINEAR", "STEPPED"):
        out = np.clip(out, np.minimum(tmin, tmax), np.maximum(tmin, tmax))
    return out


def _op_rgb_to_bw(args, p):
    return as_float(_v(args[0]))


def _op_average(args, p):
    """A vector into a float socket: the mean of its components (Cycles' NODE_CONVERT_VF)."""
    v = _v(args[0])
    return (v[:, 0] + v[:, 1] + v[:, 2]) * F32(1 / 3)


def _op_normal_map(args, p):
    """Cycles' svm_node_normal_map.  args: colour, strength, the shading normal (on the side the point
    is seen from), facing, and for tangent space the unnormalised interpolated normal, tangent and
    bitangent sign; for object space the normal matrix.  The map is applied on the front side and
    flipped with the shading normal on back faces, as Cycles does."""
    color, strength, n, facing = _v(args[0]), _f(args[1]), _v(args[2]), _f(args[3])[:, None]
    extra = args[4:]
    c = 2 * (color - F32(0.5))
    space = p["space"]
    if space == "TANGENT":
        smooth, tangent, sign = _v(extra[0]), _v(extra[1]), _f(extra[2])
        c = np.stack([c[:, 0] * strength, c[:, 1] * strength,
                      _lerp(F32(1), c[:, 2], np.clip(strength, 0, 1))], axis=1)
        b = sign[:, None] * np.cross(smooth, tangent)
        out = facing * _normalize(c[:, :1] * tangent + c[:, 1:2] * b + c[:, 2:] * smooth)
        # No tangents (no UV map): Cycles keeps the interpolated normal.
        out = np.where(((tangent * tangent).sum(axis=1) > 0)[:, None], out, n)
    else:
        if space in ("BLENDER_OBJECT", "BLENDER_WORLD"):
            c = c * np.array([1, -1, -1], F32)
        if space in ("OBJECT", "BLENDER_OBJECT"):
            out = facing * _normalize(np.einsum("nij,nj->ni", extra[0], c))
        else:
            out = facing * _normalize(c)
        st = np.maximum(strength, 0)[:, None]
        out = np.where((strength != 1)[:, None], _normalize(n + (out - n) * st), out)
    bad = ~(np.isfinite(out).all(axis=1) & (np.abs(out).sum(axis=1) > 0))
    return np.where(bad[:, None], n, out)


def _op_transform_point(args, p):
    """A 4x4 matrix (params 'matrix', rows) applied to points."""
    m = np.asarray(p["matrix"], np.float64)
    return (_v(args[0]).astype(np.float64) @ m[:3, :3].T + m[:3, 3]).astype(F32)


def _op_arith(args, p):
    """Closure arithmetic of the exporter: a op b, broadcasting a float over a colour."""
    a, b = args
    if a.ndim != b.ndim:
        a, b = _v(a), _v(b)
    return {"add": np.add, "sub": np.subtract, "mul": np.multiply, "max": np.maximum, "min": np.minimum,
            "div": _safe_div}[p["op"]](a, b)


def _op_checker(args, p):
    """Cycles' svm_checker, in float32 as Cycles computes it (the bias keeps unit coordinates off
    the cell edges)."""
    co, c1, c2, scale = _v(args[0]).astype(F32), _v(args[1]), _v(args[2]), _f(args[3]).astype(F32)
    q = (co * scale[:, None] + F32(0.000001)) * F32(0.999999)
    i = np.abs(np.floor(np.nan_to_num(q)).astype(np.int64)) % 2
    f = ((i[:, 0] == i[:, 1]) == (i[:, 2] == 1)).astype(F32)
    return f if p["output"] == "fac" else np.where(f[:, None] == 1, c1, c2)


def _op_gradient(args, p):
    """Cycles' svm_gradient, saturated."""
    co = _v(args[0]).astype(F32)
    x, y, z = co[:, 0], co[:, 1], co[:, 2]
    kind = p["type"]
    if kind == "LINEAR":
        f = x
    elif kind == "QUADRATIC":
        f = np.square(np.maximum(x, 0))
    elif kind == "EASING":
        r = np.clip(x, 0, 1)
        f = 3 * r * r - 2 * r * r * r
    elif kind == "DIAGONAL":
        f = (x + y) * F32(0.5)
    elif kind == "RADIAL":
        f = np.arctan2(y, x) / F32(2 * np.pi) + F32(0.5)
    else:
        r = np.maximum(F32(0.999999) - np.sqrt(x * x + y * y + z * z), 0)
        f = r * r if kind == "QUADRATIC_SPHERE" else r
    f = np.clip(np.nan_to_num(f), 0, 1).astype(F32)
    return f if p["output"] == "fac" else np.repeat(f[:, None], 3, axis=1)


def _op_noise(args, p):
    """Cycles' Noise Texture (procedural.noise_texture)."""
    fac, color = procedural.noise_texture(_v(args[0]), _f(args[1]), _f(args[2]), _f(args[3]), _f(args[4]),
                                          _f(args[5]), _f(args[6]), p["dimensions"], p["normalize"],
                                          p.get("type", "FBM"), _f(args[7]), _f(args[8]))
    return fac if p["output"] == "fac" else color


def _op_wave(args, p):
    """Cycles' Wave Texture (procedural.wave_texture)."""
    f = procedural.wave_texture(_v(args[0]), _f(args[1]), _f(args[2]), _f(args[3]), _f(args[4]), _f(args[5]),
                                _f(args[6]), p["type"], p["bands"], p["rings"], p["profile"])
    return f if p["output"] == "fac" else np.repeat(f[:, None], 3, axis=1)


def _op_voronoi(args, p):
    """Cycles' Voronoi Texture, 2D and 3D F1 / F2 / Smooth F1 (procedural.voronoi_texture)."""
    if p["feature"] in ("DISTANCE_TO_EDGE", "N_SPHERE_RADIUS"):
        return procedural.voronoi_edges(_v(args[0]), _f(args[1]), _f(args[2]), _f(args[3]), _f(args[4]),
                                        _f(args[7]), p["dimensions"], p["feature"], p["normalize"])
    dist, color, pos = procedural.voronoi_texture(_v(args[0]), _f(args[1]), _f(args[2]), _f(args[3]), _f(args[4]),
                                                  _f(args[5]), _f(args[6]), _f(args[7]), p["dimensions"],
                                                  p["feature"], p["metric"], p["normalize"])
    return {"distance": dist, "color": color, "position": pos}[p["output"]]


def _op_white_noise(args, p):
    value, color = procedural.white_noise(_v(args[0]), _f(args[1]), p["dimensions"])
    return value if p["output"] == "value" else color


def _op_magic(args, p):
    color = procedural.magic(_v(args[0]), _f(args[1]), p["depth"], _f(args[2]))
    return color.mean(axis=1) if p["output"] == "fac" else color


def _op_brick(args, p):
    color, fac = procedural.brick(_v(args[0]), _v(args[1]), _v(args[2]), _v(args[3]), *(_f(a) for a in args[4:]),
                                  p["offset"], p["offset_frequency"], p["squash"], p["squash_frequency"])
    return fac if p["output"] == "fac" else color


OPS: dict[str, Callable] = {
    "mix_color": _op_mix_color, "mix_float": _op_mix_float, "mix_vector": _op_mix_vector, "math": _op_math,
    "vector_math": _op_vector_math, "mapping": _op_mapping, "invert": _op_invert, "gamma": _op_gamma,
    "bright_contrast": _op_bright_contrast, "hsv": _op_hsv, "ramp": _op_ramp, "separate_xyz": _op_separate_xyz,
    "combine_xyz": _op_combine_xyz, "separate_color": _op_separate_color, "combine_color": _op_combine_color,
    "clamp": _op_clamp, "map_range": _op_map_range, "rgb_to_bw": _op_rgb_to_bw, "arith": _op_arith,
    "average": _op_average,
    "normal_map": _op_normal_map, "transform_point": _op_transform_point, "checker": _op_checker,
    "gradient": _op_gradient, "noise": _op_noise, "wave": _op_wave,
    "voronoi": _op_voronoi, "white_noise": _op_white_noise, "magic": _op_magic, "brick": _op_brick,
}


def arith(op: str, a: Expr, b: Expr) -> Expr:
    kind = "v" if "v" in (a.kind, b.kind) else "f"
    return node("arith", a, b, params=(("op", op),), kind=kind)


def is_constant(e) -> bool:
    return isinstance(e, Const)


def describe(e: Expr) -> str:
    """A stable text of an expression tree (part of the scene's lighting signature)."""
    if isinstance(e, Const):
        return repr(e.value)
    if isinstance(e, Attribute):
        return f"attr({e.name})"
    if isinstance(e, ImageTexture):
        return (f"image({e.image},{describe(e.vector)},{e.interpolation},{e.extension},{e.output},"
                f"{e.unassociate})")
    if isinstance(e, Bump):
        return f"bump[{e.invert}](" + ",".join(describe(a) for a in inputs_of(e)) + ")"
    params = ",".join(f"{k}={v if k != 'table' else hashlib.sha1(np.asarray(v, F32).tobytes()).hexdigest()[:16]}"
                      for k, v in e.params)
    return f"{e.op}[{params}](" + ",".join(describe(a) for a in e.args) + ")"
