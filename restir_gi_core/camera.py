"""Camera rays identical to Blender's camera model.

The image plane follows Blender's ``BKE_camera_params_compute_viewplane`` (the same maths Cycles uses in
``blender/camera.cpp``): the fitted sensor dimension (AUTO = the larger image side) maps to lens /
sensor (perspective) or ortho_scale (orthographic), shift is in units of that fitted dimension, and the
clip range is planar (measured along the view axis), as in Cycles' camera kernels.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import geometry as g
from . import rng
from .scene import Camera


@dataclass
class Rays:
    """A batch of rays (camera rays, or the rays of path suffixes) with what the Depth pass needs."""
    origin: np.ndarray     # (N, 3) float32
    dir: np.ndarray        # (N, 3) float32 unit
    tmax: np.ndarray       # (N,) float32 (clip end, along the ray)
    z_per_t: np.ndarray    # (N,) float32 view-axis depth per unit ray length (for the Depth pass)
    # View-axis depth at t = 0 (the clip start): a float, or (N,) where rays leave a lens.
    z_offset: float | np.ndarray = 0.0

    def rows(self, a: int, b: int) -> "Rays":
        """The rays of pixels a..b-1 (views, no copy)."""
        z = self.z_offset[a:b] if isinstance(self.z_offset, np.ndarray) else self.z_offset
        return Rays(self.origin[a:b], self.dir[a:b], self.tmax[a:b], self.z_per_t[a:b], z)

    @classmethod
    def gather(cls, parts) -> "Rays":
        """The rays idx of each (rays, idx) in parts, one batch in that order (copies)."""
        def z(r, idx):
            return r.z_offset[idx] if isinstance(r.z_offset, np.ndarray) else np.full(len(idx), r.z_offset)
        return cls(*(np.concatenate([getattr(r, f)[idx] for r, idx in parts]) for f in ("origin", "dir", "tmax", "z_per_t")),
                   np.concatenate([z(r, idx) for r, idx in parts]))

    def depth(self, idx: np.ndarray, t: np.ndarray) -> np.ndarray:
        """View-axis depth of the points at distance t along rays idx (Cycles' Depth pass)."""
        z = self.z_offset[idx] if isinstance(self.z_offset, np.ndarray) else self.z_offset
        return z + t * self.z_per_t[idx]


def aperture_points(cam: Camera, u: np.ndarray) -> np.ndarray:
    """(N, 2) points on the lens, in the camera's x, y (Cycles camera_sample_aperture): a disk by
    the concentric map, or a regular polygon of the blade count, squeezed by the aperture ratio."""
    u = np.asarray(u, np.float64)
    if cam.aperture_blades >= 3:
        n = float(cam.aperture_blades)
        corner = np.floor(u[:, 0] * n)
        a = np.sqrt(u[:, 0] * n - corner)
        b = u[:, 1] * a
        a = 1 - a
        angle = np.pi / n
        px, py = (a + b) * np.cos(angle), (a - b) * np.sin(angle)
        rot = cam.aperture_rotation + corner * 2 * angle
        p = np.stack([np.cos(rot) * px - np.sin(rot) * py, np.sin(rot) * px + np.cos(rot) * py], axis=1)
    else:
        a, b = 2 * u[:, 0] - 1, 2 * u[:, 1] - 1
        major = a * a > b * b
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(major, a, b)
            phi = np.where(major, np.pi / 4 * (b / a), np.pi / 2 - np.pi / 4 * (a / b))
        phi = np.where((a == 0) & (b == 0), 0, phi)
        p = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)
    ratio = cam.aperture_ratio if cam.aperture_ratio > 0 else 1.0
    p[:, 0] /= ratio
    return p * cam.aperture_size


def view_plane(cam: Camera, width: int, height: int, pixel_aspect: float = 1.0):
    """(xmin, xmax, ymin, ymax) of the image on the plane z = -1 (perspective) or in world units (ortho)."""
    xasp, yasp = 1.0, float(pixel_aspect)
    ycor = yasp / xasp
    fit = cam.sensor_fit
    if fit == "AUTO":
        fit = "HORIZONTAL" if xasp * width >= yasp * height else "VERTICAL"
        sensor = cam.sensor_width
    else:
        sensor = cam.sensor_width if fit == "HORIZONTAL" else cam.sensor_height
    pixsize = cam.ortho_scale if cam.type == "ORTHO" else sensor / cam.lens
    viewfac = width if fit == "HORIZONTAL" else ycor * height
    pixsize /= viewfac
    xmin, xmax = -0.5 * width, 0.5 * width
    ymin, ymax = -0.5 * ycor * height, 0.5 * ycor * height
    dx, dy = cam.shift_x * viewfac, cam.shift_y * viewfac
    return ((xmin + dx) * pixsize, (xmax + dx) * pixsize, (ymin + dy) * pixsize, (ymax + dy) * pixsize)


def generate_rays(cam: Camera, width: int, height: int, jitter: np.ndarray | None,
                  pixel_aspect: float = 1.0, pixels: tuple | None = None, lens: np.ndarray | None = None) -> Rays:
    """One ray per pixel, row-major with row 0 at the top of the image.

    jitter: (H*W, 2) uniforms inside each pixel (box filter of width 1), or None for pixel centres.
    pixels: (a, b) for the rays of pixels a..b-1 only (jitter then has b - a rows), or an array of
    pixel indices.
    lens: (N, 2) uniforms of the point on the aperture, for depth of field (cam.aperture_size > 0).
    """
    xmin, xmax, ymin, ymax = view_plane(cam, width, height, pixel_aspect)
    if isinstance(pixels, np.ndarray):
        flat = pixels
    else:
        a, b = pixels if pixels is not None else (0, width * height)
        flat = np.arange(a, b)
    ii = (flat % width).astype(np.float64)
    jj = (flat // width).astype(np.float64)
    if jitter is None:
        jx = jy = 0.5
    else:
        jx, jy = jitter[:, 0].astype(np.float64), jitter[:, 1].astype(np.float64)
    x = xmin + (ii + jx) / width * (xmax - xmin)
    y = ymax - (jj + jy) / height * (ymax - ymin)
    m = cam.matrix
    rot = m[:3, :3]
    # Remove scale from the camera matrix (Blender ignores camera object scale for the view).
    scale = np.linalg.norm(rot, axis=0)
    rot = rot / np.where(scale > 0, scale, 1)
    pos = m[:3, 3]
    forward = -rot[:, 2]
    n = len(x)
    if cam.aperture_size > 0 and lens is not None:
        return _lens_rays(cam, x, y, rot, pos, aperture_points(cam, lens))
    if cam.type == "ORTHO":
        local_o = np.stack([x, y, np.full(n, -cam.clip_start)], axis=1)
        origin = g.matmul3(local_o, rot.T) + pos
        d = np.broadcast_to(forward, (n, 3)).copy()
        tmax = np.full(n, max(cam.clip_end - cam.clip_start, 0.0))
        z_per_t = np.ones(n)
        zoff = cam.clip_start
    else:
        local_d = np.stack([x, y, -np.ones(n)], axis=1)
        inv_len = 1.0 / np.linalg.norm(local_d, axis=1)
        local_d *= inv_len[:, None]
        d = g.matmul3(local_d, rot.T)
        cos = inv_len                    # cos of the angle to the view axis (local_d.z = -1 before norm)
        origin = pos + d * (cam.clip_start / cos)[:, None]
        tmax = (cam.clip_end - cam.clip_start) / cos
        z_per_t = cos
        zoff = cam.clip_start
    return Rays(origin.astype(np.float32), d.astype(np.float32), tmax.astype(np.float32),
                      z_per_t.astype(np.float32), zoff)


def _lens_rays(cam: Camera, x, y, rot, pos, lens) -> Rays:
    """Rays through a thin lens (Cycles camera_sample_perspective / _orthographic): from a point
    on the aperture towards where the pinhole ray meets the plane of focus, starting at the near
    clip (measured along the pinhole ray, as Cycles clips)."""
    n = len(x)
    focus = max(cam.focus_distance, 1e-5)
    lens3 = np.stack([lens[:, 0], lens[:, 1], np.zeros(n)], axis=1)
    if cam.type == "ORTHO":
        base = np.stack([x, y, np.zeros(n)], axis=1)
        d = np.array([0.0, 0.0, -focus]) - lens3
        d /= np.linalg.norm(d, axis=1)[:, None]
        start = base + lens3 + d * (cam.clip_start / -d[:, 2])[:, None]
        tmax = np.full(n, max(cam.clip_end - cam.clip_start, 0.0))
        zoff = cam.clip_start
    else:
        pin = np.stack([x, y, -np.ones(n)], axis=1)
        z_inv = np.linalg.norm(pin, axis=1)            # 1 / cos of the pinhole ray to the view axis
        d = pin * focus - lens3
        d /= np.linalg.norm(d, axis=1)[:, None]
        start = lens3 + d * (cam.clip_start * z_inv)[:, None]
        tmax = (cam.clip_end - cam.clip_start) * z_inv
        zoff = -d[:, 2] * cam.clip_start * z_inv       # view-axis depth of the start point
    origin = g.matmul3(start, rot.T) + pos
    dw = g.matmul3(d, rot.T)
    return Rays(origin.astype(np.float32), dw.astype(np.float32), tmax.astype(np.float32),
                (-d[:, 2]).astype(np.float32), zoff)


def project(cam: Camera, width: int, height: int, points: np.ndarray, pixel_aspect: float = 1.0):
    """World points -> (column, row) in pixels (float, row 0 at the top) and view-axis depth.

    The inverse of generate_rays; used to reproject visible points into the previous frame.
    """
    xmin, xmax, ymin, ymax = view_plane(cam, width, height, pixel_aspect)
    rot = cam.matrix[:3, :3]
    scale = np.linalg.norm(rot, axis=0)
    rot = rot / np.where(scale > 0, scale, 1)
    pc = g.matmul3(np.asarray(points, np.float64) - cam.matrix[:3, 3], rot)
    depth = -pc[:, 2]
    if cam.type == "ORTHO":
        x, y = pc[:, 0], pc[:, 1]
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            x, y = pc[:, 0] / depth, pc[:, 1] / depth
    col = (x - xmin) / (xmax - xmin) * width
    row = (ymax - y) / (ymax - ymin) * height
    return col, row, depth


def sample_rays(cam: Camera, settings, seed: int, sample: int, pixels: tuple | None = None, count: int = 0,
                stratum: int | None = None):
    """The path keys and jittered camera rays of one sample (one path or reservoir chain per pixel);
    pixels = (a, b): of pixels a..b-1 only (the same keys and rays as those rows of the whole frame).
    count > 1: the jitter and the lens position are number `stratum` (default: sample) of `count`
    stratified across the pixel's camera paths (rng.stratified_2d)."""
    a, b = pixels if pixels is not None else (0, settings.width * settings.height)
    return sample_rays_at(cam, settings, seed, sample, (a, b), np.arange(b - a), count,
                          sample if stratum is None else stratum, point_set=0)


def sample_rays_at(cam: Camera, settings, seed: int, sample, pixels: tuple, rows: np.ndarray, count: int,
                   stratum, point_set: int = 1):
    """sample_rays for some of the pixels a..b-1 (rows, indices from a): their jitter and lens
    position are number `stratum` of `count` (count > 1) of stratified point set `point_set`
    (point set 0 is sample_rays'), or uniform.  sample and stratum: one number, or one per row
    (rows may then repeat: several samples of a pixel in one call)."""
    a, b = pixels
    keys = rng.path_keys_at(seed, sample, a + rows)
    if count > 1:
        jitter = rng.stratified_2d(seed, "pixel_jitter", point_set, stratum, count, b, a, rows)
        lens = (rng.stratified_2d(seed, "lens", point_set, stratum, count, b, a, rows) if cam.aperture_size > 0
                else None)
    else:
        jitter = rng.uniform(keys, "pixel_jitter", 0, 2)
        lens = rng.uniform(keys, "lens", 0, 2) if cam.aperture_size > 0 else None
    rays = generate_rays(cam, settings.width, settings.height, jitter, settings.pixel_aspect, a + rows, lens)
    return keys, rays
