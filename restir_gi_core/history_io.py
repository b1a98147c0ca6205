"""ReSTIR GI history on disk, so an interrupted animation render resumes with its reservoirs.

One ``.npz`` per (scene, view layer): plain arrays plus a JSON header, read with
``allow_pickle=False``; written to a temporary file and moved into place (atomic on one filesystem),
so a crash mid-write leaves the previous file intact.
"""
from __future__ import annotations

import dataclasses
import json
import os
import re
import tempfile

import numpy as np

from .bsdf import Lobes
from .microfacet import MicrofacetLobe
from .gbuffer import GBuffer, Receivers
from .history import ChainState, History
from .reservoir import Reservoirs
from .restir_di import LightReservoirs
from .scene import Camera, FlatGeometry
from .tracer import Tracer

FORMAT = 11  # 2: isotropic error bounds stored as (N,); 3: suffix path records and the lighting signature;
             # 4: each reservoir's target and Jacobian term at its holder; 5: float32 sample points and L_o;
             # 6: each receiver's BSDF lobes; 7: with their bump- and normal-mapped normals;
             # 8: Cycles' closures (microfacet lobes with sample weights); 9: sheen lobes (ltc_a, ltc_b);
             # 10: ReSTIR DI's light reservoirs; 11: the render-space origin
_GEOM = ("v0", "v1", "v2", "ng", "area", "corner_normals", "smooth", "material", "instance", "primitive",
         "inst_tri_count", "tri_lookup")
_GBUF = ("valid", "tri", "inst", "prim", "b1", "b2", "depth")
_RECV = ("xv", "xv_err", "ng", "ns", "t", "b", "wo_local", "material", "valid")
_LOBES = ("diffuse", "sw_diffuse", "mf_weight", "sw_mf", "detail", "n_base", "n_spec")
_MICROFACET = tuple(f.name for f in dataclasses.fields(MicrofacetLobe))


def path_for(directory: str, key) -> str:
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", "__".join(str(k) for k in key)) or "history"
    return os.path.join(directory, f"restir_history_{name}.npz")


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
        if ch.direct is not None:
            for f in dataclasses.fields(LightReservoirs):
                arrays[f"c{c}.di.{f.name}"] = getattr(ch.direct, f.name)
    cam = dataclasses.asdict(hist.camera)
    cam["matrix"] = np.asarray(hist.camera.matrix).tolist()
    meta = {"format": FORMAT, "key": list(hist.key), "frame": hist.frame, "camera": cam,
            "camera_name": hist.camera_name, "inst_keys": [list(k[:1]) + [list(k[1])] + list(k[2:]) for k in hist.inst_keys],
            "chains": len(hist.chains), "signature": hist.scene_signature.hex(), "stale": hist.stale,
            "lighting": hist.lighting.hex() if hist.lighting is not None else None,
            "origin": [float(x) for x in hist.origin]}
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    path = path_for(directory, key)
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
    """The saved history if it belongs to `frame` and these settings, else None."""
    path = path_for(directory, key)
    if not os.path.exists(path):
        return None
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(bytes(z["meta"]).decode())
        if meta.get("format") != FORMAT or meta["frame"] != frame or tuple(meta["key"]) != settings.history_key():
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
            chains.append(ChainState(gb, res, z[f"c{c}.radius"], direct))
    cam = meta["camera"]
    camera = Camera(**{**cam, "matrix": np.array(cam["matrix"])})
    inst_keys = [(k[0], tuple(k[1]), *k[2:]) for k in meta["inst_keys"]]
    return History(tuple(meta["key"]), meta["frame"], camera, meta["camera_name"], geom, Tracer(geom, threads=threads),
                   inst_keys, chains, bytes.fromhex(meta["signature"]), meta["stale"],
                   lighting=bytes.fromhex(meta["lighting"]) if meta.get("lighting") else None,
                   origin=np.array(meta["origin"], np.float64))
