"""ReSTIR GI history on disk, so an interrupted animation render resumes with its reservoirs.

One ``.npz`` per (scene, view layer) and frame: plain arrays plus a JSON header, read with
``allow_pickle=False``; written to a temporary file and moved into place (atomic on one filesystem),
so a crash mid-write leaves the previous file intact and a reader never sees half a file.  Files are
per frame so that the chunks of one animation on a render farm, rendered by several processes into
one shared folder, never write the same file: a chunk starting at frame a reads the file of frame
a - 1 that the chunk before it left (``history_cache`` removes a writer's own older files).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
import tempfile
import zipfile
import zlib

import numpy as np

from .bsdf import Lobes
from .microfacet import MicrofacetLobe
from .gbuffer import GBuffer, Receivers
from .history import ChainState, History
from .reservoir import Reservoirs
from .restir_di import LightReservoirs
from .scene import Camera, FlatGeometry
from .tracer import Tracer

FORMAT = 15  # 2: isotropic error bounds stored as (N,); 3: suffix path records and the lighting signature;
             # 4: each reservoir's target and Jacobian term at its holder; 5: float32 sample points and L_o;
             # 6: each receiver's BSDF lobes; 7: with their bump- and normal-mapped normals;
             # 8: Cycles' closures (microfacet lobes with sample weights); 9: sheen lobes (ltc_a, ltc_b);
             # 10: ReSTIR DI's light reservoirs; 11: the render-space origin; 12: the cache key;
             # 13: the light layout, sources and radiance (ReSTIR DI across light strength changes);
             # 14: no reservoir holds light through a specular x_s (with several direct-light paths);
             # 15: targets are the RGB norm of the contribution (shift.py), no longer luminance products
_GEOM = ("v0", "v1", "v2", "ng", "area", "corner_normals", "smooth", "material", "instance", "primitive",
         "inst_tri_count", "tri_lookup")
_GBUF = ("valid", "tri", "inst", "prim", "b1", "b2", "depth")
_RECV = ("xv", "xv_err", "ng", "ns", "t", "b", "wo_local", "material", "valid")
_LOBES = ("diffuse", "sw_diffuse", "mf_weight", "sw_mf", "detail", "n_base", "n_spec")
_MICROFACET = tuple(f.name for f in dataclasses.fields(MicrofacetLobe))


def _key_text(key) -> str:
    return repr(tuple(str(k) for k in key))


def path_for(directory: str, key, frame: int) -> str:
    """The file of the history `key` left after rendering `frame`.  The name is readable (the key's
    parts, sanitised) plus a hash of the exact key, so keys that sanitise alike ("Shot A", "Shot_A")
    get different files; the header holds the key too (load checks it)."""
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", "__".join(str(k) for k in key)) or "history"
    tag = hashlib.blake2b(_key_text(key).encode(), digest_size=4).hexdigest()
    return os.path.join(directory, f"restir_history_{name}_{tag}_f{int(frame)}.npz")


def save(directory: str, key, hist: History) -> str:
    os.makedirs(directory, exist_ok=True)
    arrays = {f"geom.{k}": getattr(hist.geom, k) for k in _GEOM}
    for c, ch in enumerate(hist.chains):
        for k in _GBUF:
            arrays[f"c{c}.gbuf.{k}"] = getattr(ch.gbuf, k)
        for k in _RECV:
            arrays[f"c{c}.recv.{k}"] = getattr(ch.gbuf.recv, k)
        for k in _LOBES:
            v = getattr(ch.gbuf.recv.lobes, k)
            if v is not None:
                arrays[f"c{c}.lobes.{k}"] = v
        if ch.gbuf.recv.lobes.mf is not None:
            for k in _MICROFACET:
                arrays[f"c{c}.lobes.mf.{k}"] = getattr(ch.gbuf.recv.lobes.mf, k)
        for k, v in ch.temporal.arrays().items():
            arrays[f"c{c}.res.{k}"] = v
        arrays[f"c{c}.radius"] = ch.radius
        if ch.direct_variance is not None:
            arrays[f"c{c}.direct_variance"] = ch.direct_variance
        if ch.direct is not None:
            for f in dataclasses.fields(LightReservoirs):
                arrays[f"c{c}.di.{f.name}"] = getattr(ch.direct, f.name)
    cam = dataclasses.asdict(hist.camera)
    cam["matrix"] = np.asarray(hist.camera.matrix).tolist()
    meta = {"format": FORMAT, "key": list(hist.key), "frame": hist.frame, "camera": cam,
            "camera_name": hist.camera_name, "inst_keys": [list(k[:1]) + [list(k[1])] + list(k[2:]) for k in hist.inst_keys],
            "chains": len(hist.chains), "signature": hist.scene_signature.hex(), "stale": hist.stale,
            "lighting": hist.lighting.hex() if hist.lighting is not None else None,
            "origin": [float(x) for x in hist.origin], "cache_key": _key_text(key),
            "light_layout": hist.light_layout.hex() if hist.light_layout is not None else None}
    if hist.light_sources is not None:
        arrays["lights.sources"] = hist.light_sources
        arrays["lights.radiance"] = hist.light_radiance
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    path = path_for(directory, key, hist.frame)
    fd, tmp = tempfile.mkstemp(dir=directory, suffix=".tmp.npz")
    os.close(fd)
    try:
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def load(directory: str, key, frame: int, settings, threads=None):
    """The saved history if it belongs to `frame` and these settings, else None.  A file that cannot
    be read (truncated, damaged, from another writer's crash) or whose arrays do not fit together
    raises ValueError naming the file and the problem; the caller starts afresh
    (history_cache.HistoryCache warns)."""
    path = path_for(directory, key, frame)
    if not os.path.exists(path):
        return None
    try:
        try:
            hist = _read(path, frame, settings, _key_text(key))
        except FileNotFoundError:      # its writer replaced or removed it after the check above
            return None
        if hist is not None:
            _check(hist, settings.width * settings.height)
    except (zipfile.BadZipFile, EOFError, zlib.error, json.JSONDecodeError, KeyError, TypeError, IndexError,
            ValueError) as e:
        raise ValueError(f"{os.path.basename(path)} is damaged or inconsistent ({type(e).__name__}: {e})") from None
    if hist is None:
        return None
    geom = hist.geom
    hist.tracer = Tracer(geom, threads=threads)
    return hist


def _check(hist: History, n: int):
    """Raise ValueError unless every array of a loaded history fits the others: per-pixel arrays of
    n rows, geometry arrays of one length, indices in range, finite non-negative weights."""
    def need(ok, what):
        if not ok:
            raise ValueError(what)
    g = hist.geom
    t = len(g.v0)
    for k in _GEOM[:10]:
        need(len(getattr(g, k)) == t, f"geometry array {k} has {len(getattr(g, k))} rows, not {t}")
    need(len(g.inst_tri_count) == len(hist.inst_keys), "instance counts do not match the instance keys")
    need(int(g.inst_tri_count.sum()) == len(g.tri_lookup), "the triangle lookup does not match the instances")
    need(len(g.tri_lookup) == 0 or (g.tri_lookup.min() >= -1 and g.tri_lookup.max() < t), "triangle lookup out of range")
    need(all(np.isfinite(getattr(g, k)).all() for k in ("v0", "v1", "v2", "ng", "area")), "non-finite geometry")
    need(np.isfinite(hist.origin).all() and np.isfinite(hist.camera.matrix).all(), "non-finite camera or origin")
    instances = len(g.inst_tri_count)
    for c, ch in enumerate(hist.chains):
        gb = ch.gbuf
        for k in _GBUF:
            need(len(getattr(gb, k)) == n, f"chain {c}: G-buffer {k} is not one row per pixel")
        for k in _RECV:
            need(len(getattr(gb.recv, k)) == n, f"chain {c}: receiver {k} is not one row per pixel")
        need(np.all((gb.tri[gb.valid] >= 0) & (gb.tri[gb.valid] < t)), f"chain {c}: G-buffer triangles out of range")
        need(len(ch.radius) == n, f"chain {c}: spatial radii are not one per pixel")
        need(ch.direct_variance is None or len(ch.direct_variance) == n,
             f"chain {c}: direct-light variances are not one per pixel")
        res = ch.temporal
        for k, v in res.arrays().items():
            need(len(v) == n, f"chain {c}: reservoir {k} is not one row per pixel")
        need(np.all(res.s_inst < instances), f"chain {c}: reservoir instances out of range")
        for k in ("W", "M", "wsum", "p_hat"):
            v = getattr(res, k)
            need(np.isfinite(v).all() and (v >= 0).all(), f"chain {c}: reservoir {k} not finite and >= 0")
        if ch.direct is not None:
            for f in dataclasses.fields(LightReservoirs):
                need(len(getattr(ch.direct, f.name)) == n, f"chain {c}: light reservoir {f.name} is not one per pixel")
            need(np.all(ch.direct.tri < t), f"chain {c}: light reservoir triangles out of range")
            need(np.all(ch.direct.inst < instances), f"chain {c}: light reservoir instances out of range")
            for k in ("W", "M", "p_hat"):
                v = getattr(ch.direct, k)
                need(np.isfinite(v).all() and (v >= 0).all(), f"chain {c}: light reservoir {k} not finite and >= 0")
    if hist.light_sources is not None:
        need(hist.light_radiance is not None and hist.light_radiance.shape == (len(hist.light_sources), 3)
             and np.isfinite(hist.light_radiance).all(), "light entries and their radiance do not match")


def _read(path: str, frame: int, settings, key_text: str):
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(bytes(z["meta"]).decode())
        if (meta.get("format") != FORMAT or meta["frame"] != frame or tuple(meta["key"]) != settings.history_key()
                or meta.get("cache_key") != key_text):
            return None
        geom = FlatGeometry(**{k: z[f"geom.{k}"] for k in _GEOM}, materials=[])
        chains = []
        for c in range(meta["chains"]):
            lobes = Lobes(**{k: z[f"c{c}.lobes.{k}"] for k in _LOBES if f"c{c}.lobes.{k}" in z.files})
            if f"c{c}.lobes.mf.kind" in z.files:
                lobes.mf = MicrofacetLobe(**{k: z[f"c{c}.lobes.mf.{k}"] for k in _MICROFACET})
            recv = Receivers(*(z[f"c{c}.recv.{k}"] for k in _RECV), lobes=lobes)
            gb = GBuffer(*(z[f"c{c}.gbuf.{k}"] for k in _GBUF), recv=recv)
            res = Reservoirs(**{f.name: z[f"c{c}.res.{f.name}"] for f in dataclasses.fields(Reservoirs)})
            direct = None
            if f"c{c}.di.kind" in z.files:
                direct = LightReservoirs(**{f.name: z[f"c{c}.di.{f.name}"] for f in dataclasses.fields(LightReservoirs)})
            dvar = z[f"c{c}.direct_variance"] if f"c{c}.direct_variance" in z.files else None
            chains.append(ChainState(gb, res, z[f"c{c}.radius"], direct, dvar))
        sources = z["lights.sources"].astype(np.int64) if "lights.sources" in z.files else None
        radiance = z["lights.radiance"].astype(np.float64) if "lights.radiance" in z.files else None
    cam = meta["camera"]
    camera = Camera(**{**cam, "matrix": np.array(cam["matrix"])})
    inst_keys = [(k[0], tuple(k[1]), *k[2:]) for k in meta["inst_keys"]]
    return History(tuple(meta["key"]), meta["frame"], camera, meta["camera_name"], geom, None, inst_keys, chains, bytes.fromhex(meta["signature"]), meta["stale"],
                   lighting=bytes.fromhex(meta["lighting"]) if meta.get("lighting") else None,
                   origin=np.array(meta["origin"], np.float64),
                   light_layout=bytes.fromhex(meta["light_layout"]) if meta.get("light_layout") else None,
                   light_sources=sources, light_radiance=radiance)
