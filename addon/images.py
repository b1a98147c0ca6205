"""Blender images -> the core's textures.Image, loaded the way Cycles loads them from Blender.

What Cycles' Blender image loader does (``intern/cycles/blender/image.cpp``), with Blender's own
decoded pixels: a float image is scene-linear and already premultiplied; an 8-bit image is kept as
bytes, premultiplied (``c * a / 255``, Blender's byte buffers are straight) unless it holds data,
ignores its alpha or packs a channel in it, and sRGB bytes are decoded after interpolation.
Image sequences and UDIM tiles are read per file, movies frame by frame as Blender decodes them, and
colour spaces other than sRGB and the linear ones through Blender's own colour management; an image
is cached across frames while nothing that shapes its texels changes.

``Image.pixels`` only returns floats, so an 8-bit image passes through a float32 copy while it is
read (4 bytes per channel, freed at once); what the render keeps is the byte texels.
"""
from __future__ import annotations

import os
import re
import tempfile

import bpy
import mathutils
import numpy as np

from ._core import core

SRGB_SPACES = {"sRGB", "sRGB OETF"}
# Linear colour spaces of 8-bit images and Blender's own conversion of each to scene linear
# (mathutils.Color, Blender's OCIO config); Cycles converts them at load, so they are kept as floats.
LINEAR_CONVERSIONS = {"Linear Rec.709": "from_rec709_linear_to_scene_linear", "Working Space": None,
                      "Linear Rec.2020": "from_rec2020_linear_to_scene_linear", "ACEScg": "from_acescg_to_scene_linear",
                      "ACES2065-1": "from_aces_to_scene_linear", "Linear CIE-XYZ D65": "from_xyz_d65_to_scene_linear"}


def _to_scene_linear(name: str):
    """The 3x3 matrix taking a linear colour space to scene linear (None: already scene linear)."""
    fn = LINEAR_CONVERSIONS.get(name)
    if fn is None:
        return None
    cols = [tuple(getattr(mathutils.Color(tuple(np.eye(3)[i])), fn)()) for i in range(3)]
    return np.array(cols, np.float32).T
_CACHE: dict = {}      # key of an image's state -> core Image (the previous frames' images)


def _through_colour_management(rgb: np.ndarray, space: str) -> np.ndarray:
    """Straight 8-bit RGB in a non-linear colour space (AgX Log, Display P3, Rec.1886, ...) ->
    scene-linear float32 RGB, converted by Blender's own OpenColorIO config.

    Cycles converts such an image once as it loads it, with OCIO, on straight colour and keeps
    half floats (``ImageMetaData::finalize``, ``ColorSpaceManager::to_scene_linear``).  The bpy API
    has no colour conversion for images, but Blender converts a byte image to scene linear when it
    writes it as OpenEXR: a temporary image in that colour space, opaque so no alpha is applied,
    is written and read back."""
    h, w = rgb.shape[:2]
    tmp = bpy.data.images.new("restir_gi colour conversion", w, h, alpha=True)
    try:
        tmp.colorspace_settings.name = space      # before the pixels: a generated image regenerates on change
        px = np.ones((h, w, 4), np.float32)
        px[..., :3] = rgb * np.float32(1 / 255)
        tmp.pixels.foreach_set(px.ravel())
        with tempfile.TemporaryDirectory() as folder:
            tmp.filepath_raw = os.path.join(folder, "converted.exr")
            tmp.file_format = "OPEN_EXR"
            tmp.save()
            out = bpy.data.images.load(tmp.filepath_raw, check_existing=False)
            try:
                lin = _pixels(out)
            finally:
                bpy.data.images.remove(out)
    finally:
        bpy.data.images.remove(tmp)
    if lin is None or lin.shape[:2] != (h, w):
        raise RuntimeError(f"Blender did not convert colour space '{space}'")
    return np.nan_to_num(lin[..., :3], nan=0.0, posinf=0.0, neginf=0.0)


def frame_number(user, frame: int) -> int:
    """The image frame an Image User shows at scene frame `frame` (Blender's
    BKE_image_user_frame_get): offset from its start frame, cyclic or clamped to its duration."""
    length = user.frame_duration
    if length == 0:
        return 0
    f = frame - user.frame_start + 1
    if user.use_cyclic:
        f %= length
        if f < 0:
            f += length
        if f == 0:
            f = length
    f = min(max(f, 0), length)
    return f + user.frame_offset


def _frame_path(path: str, number: int) -> str:
    """A sequence file's path for another frame: its last run of digits, same width."""
    head, tail = os.path.split(path)
    m = list(re.finditer(r"\d+", tail))
    if not m:
        return path
    last = m[-1]
    return os.path.join(head, tail[:last.start()] + str(number).zfill(len(last.group())) + tail[last.end():])


def _acquire_movie_frame(img, framenr: int) -> None:
    """Make ``img.pixels`` return frame `framenr` of a movie.

    ``Image.pixels`` reads the frame an image user last acquired (the image's last frame), and
    a node's Image User cannot acquire one from Python; a temporary Texture's image user can
    (``Texture.evaluate``).  Blender decodes the frame, as it does for Cycles."""
    tex = bpy.data.textures.new("restir_gi movie frame", "IMAGE")
    try:
        tex.image = img
        tex.image_user.frame_current = framenr
        tex.evaluate((0.0, 0.0, 0.0))
    finally:
        bpy.data.textures.remove(tex)


def _pixels(img):
    w, h = img.size[0], img.size[1]
    c = img.channels
    if w == 0 or h == 0 or c == 0:
        return None
    px = np.empty(w * h * c, np.float32)
    img.pixels.foreach_get(px)
    return px.reshape(h, w, c)


def _builtin(img) -> bool:
    """Cycles reads packed, generated and movie images through Blender (its Blender image loader),
    the others from their files (through OpenImageIO), which associates a straight alpha."""
    return bool(img.packed_file) or img.source in ("GENERATED", "MOVIE")


def _texels(img, warnings: list, builtin: bool | None = None):
    """(texels, srgb) as Cycles keeps them, from a loaded bpy image.  builtin: how Cycles reads
    the image (None: from the image itself; a sequence frame or UDIM tile loaded on its own is not)."""
    px = _pixels(img)
    if px is None:
        warnings.append(f"image '{img.name}' has no pixels (missing file?): rendered magenta, as Cycles does")
        return core.textures.MISSING.reshape(1, 1, 4).copy(), False
    settings = img.colorspace_settings
    data = bool(getattr(settings, "is_data", False)) or settings.name in ("Non-Color", "Raw", "Generic Data")
    ignore = img.alpha_mode == "NONE"
    packed = img.alpha_mode == "CHANNEL_PACKED"
    builtin = _builtin(img) if builtin is None else builtin
    if img.is_float:
        tex = core.textures.as_rgba(px)
        srgb = False
        straight = not builtin and img.alpha_mode == "STRAIGHT" and not (data or ignore or packed)
        if not builtin and settings.name in SRGB_SPACES and not data:
            # Cycles' file loader keeps a 16-bit sRGB file encoded, associates its alpha there
            # (c * a, as for bytes) and decodes after interpolation.  Blender's float pixels are
            # decoded and premultiplied: recover the file's straight encoded values.
            a = tex[..., 3:4]
            with np.errstate(divide="ignore", invalid="ignore"):
                lin = np.where(a > 0, tex[..., :3] / a, 0.0) if not (ignore or packed) else tex[..., :3]
            enc = core.textures.linear_to_srgb(lin)
            if straight:
                enc = enc * a
            tex[..., :3] = enc
            srgb = True
        # Otherwise Blender's float pixels are already what Cycles keeps: scene linear and
        # premultiplied (Blender associates a float file's alpha as it loads it).
    else:
        tex = core.textures.as_rgba(np.rint(px * 255).astype(np.uint8))
        del px
        srgb = settings.name in SRGB_SPACES and not data
        linear = not data and settings.name in LINEAR_CONVERSIONS
        if not (data or srgb or linear):
            # Converted on straight colour, then associated with alpha, as Cycles does.
            f = np.empty(tex.shape, np.float32)
            f[..., :3] = _through_colour_management(tex[..., :3], settings.name)
            f[..., 3] = tex[..., 3] * np.float32(1 / 255)
            if not (ignore or packed):
                f[..., :3] *= f[..., 3:4]
            if ignore:
                f[..., 3] = 1.0
            return f, False
        if not (data or ignore or packed):
            a = tex[..., 3:4].astype(np.uint16)
            tex[..., :3] = (tex[..., :3].astype(np.uint16) * a // 255).astype(np.uint8)
        m = _to_scene_linear(settings.name) if linear else None
        if m is not None:
            f = tex.astype(np.float32) * np.float32(1 / 255)
            f[..., :3] = f[..., :3] @ m.T
            tex = f
    if ignore:
        tex[..., 3] = 255 if tex.dtype == np.uint8 else 1.0
    return tex, srgb


def _load_file(path: str):
    """A bpy image of one file (a sequence frame, a UDIM tile); the caller removes it."""
    return bpy.data.images.load(path, check_existing=False)


def image_to_core(img, frame: int, user, warnings: list):
    """The core Image of a bpy image at scene frame `frame` (user: the node's Image User)."""
    source = img.source
    framenr = frame_number(user, frame) if (user is not None and source in ("SEQUENCE", "MOVIE")) else 0
    key = (img.as_pointer(), img.name_full, bpy.path.abspath(img.filepath_raw), source, framenr,
           tuple(img.size), img.colorspace_settings.name, img.alpha_mode, img.is_float, bool(img.packed_file))
    if not img.is_dirty and key in _CACHE:
        return _CACHE[key]
    data = bool(getattr(img.colorspace_settings, "is_data", False)) or img.colorspace_settings.name == "Non-Color"
    unassociate = not (data or img.alpha_mode in ("NONE", "CHANNEL_PACKED"))
    tiles = {}
    if source == "TILED":
        base = bpy.path.abspath(img.filepath_raw)
        for tile in img.tiles:
            path = base.replace("<UDIM>", str(tile.number))
            if not os.path.exists(path):
                warnings.append(f"image '{img.name}': UDIM tile {tile.number} not found ({path})")
                continue
            other = _load_file(path)
            try:
                other.colorspace_settings.name = img.colorspace_settings.name
                other.alpha_mode = img.alpha_mode
                tiles[tile.number], srgb = _texels(other, warnings, builtin=False)
            finally:
                bpy.data.images.remove(other)
        texels = tiles.get(1001, core.textures.MISSING.reshape(1, 1, 4).copy())
        srgb = not data and img.colorspace_settings.name in SRGB_SPACES and not img.is_float
    elif source == "SEQUENCE" and framenr:
        path = _frame_path(bpy.path.abspath(img.filepath_raw), framenr)
        if os.path.exists(path):
            other = _load_file(path)
            try:
                other.colorspace_settings.name = img.colorspace_settings.name
                other.alpha_mode = img.alpha_mode
                texels, srgb = _texels(other, warnings, builtin=False)
            finally:
                bpy.data.images.remove(other)
        else:
            warnings.append(f"image '{img.name}': frame {framenr} not found ({path}): rendered magenta")
            texels, srgb = core.textures.MISSING.reshape(1, 1, 4).copy(), False
    else:
        if source == "MOVIE" and framenr:
            _acquire_movie_frame(img, framenr)
        texels, srgb = _texels(img, warnings)
    out = core.textures.Image(img.name, texels, srgb=srgb, unassociate=unassociate, tiles=tiles)
    if not img.is_dirty:
        _CACHE[key] = out
    return out


class Images:
    """The images one scene export uses, in the order nodes.ImageTexture indexes them."""

    def __init__(self, frame: int, warnings: list):
        self.frame = frame
        self.warnings = warnings
        self.images: list = []
        self._index: dict = {}

    def index(self, img, user=None) -> int:
        framenr = frame_number(user, self.frame) if (user is not None and img.source in ("SEQUENCE", "MOVIE")) else 0
        key = (img.as_pointer(), framenr)
        if key not in self._index:
            self._index[key] = len(self.images)
            self.images.append(image_to_core(img, self.frame, user, self.warnings))
        return self._index[key]
