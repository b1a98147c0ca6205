"""OIDN through Blender's compositor, on images already in memory: Image nodes (the noisy image,
Denoising Albedo, Denoising Normal) -> Denoise -> output, in a scene of its own with no Render
Layers node, so ``bpy.ops.render.render`` renders nothing and only composites (in background mode
too).  Its wall time is the study's denoise time, measured the same way for every renderer."""
from __future__ import annotations

import os
import tempfile
import time

import bpy
import numpy as np

from ..harness import configure_output
from ..images import read_exr

SCENE = "study_oidn"


def _image(name, a):
    """A float bpy image holding a (H, W, >=3) array (top row first; Blender's rows start at the bottom)."""
    h, w = a.shape[:2]
    im = bpy.data.images.new(name, w, h, float_buffer=True, alpha=True)
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., :3] = np.asarray(a, np.float32)[::-1, :, :3]
    im.pixels.foreach_set(rgba.ravel())
    im.update()
    return im


def oidn(img, albedo, normal):
    """(denoised RGB, wall seconds of the compositing) of img with its guides: Blender's Denoise node
    with its defaults (HDR, prefilter Accurate, quality following the scene), as Cycles' own OIDN
    denoiser runs on Cycles' Denoising Albedo / Normal."""
    h, w = img.shape[:2]
    sc = bpy.data.scenes.new(SCENE)
    images = []
    try:
        sc.render.engine = "BLENDER_WORKBENCH"
        sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = w, h, 100
        if hasattr(sc, "compositing_node_group"):        # Blender 5.0
            ng = bpy.data.node_groups.new(SCENE, "CompositorNodeTree")
            sc.compositing_node_group = ng
            ng.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
            target = ng.nodes.new("NodeGroupOutput").inputs[0]
        else:                                            # Blender 4.x: the scene's own tree
            sc.use_nodes = True
            ng = sc.node_tree
            ng.nodes.clear()
            target = ng.nodes.new("CompositorNodeComposite").inputs["Image"]
        dn = ng.nodes.new("CompositorNodeDenoise")
        for name, a, sock in (("image", img, "Image"), ("albedo", albedo, "Albedo"), ("normal", normal, "Normal")):
            node = ng.nodes.new("CompositorNodeImage")
            node.image = _image(f"{SCENE}_{name}", a)
            images.append(node.image)
            ng.links.new(node.outputs["Image"], dn.inputs[sock])
        ng.links.new(dn.outputs[0], target)
        sc.render.use_compositing = True
        with tempfile.TemporaryDirectory() as d:
            configure_output(sc, os.path.join(d, "oidn_"))
            t0 = time.perf_counter()
            bpy.ops.render.render(write_still=True, scene=sc.name)
            seconds = time.perf_counter() - t0
            files = [f for f in os.listdir(d) if f.endswith(".exr")]
            if not files:
                raise RuntimeError("the compositor wrote no EXR")
            out = read_exr(os.path.join(d, files[0]))["Composite"][..., :3].astype(np.float64)
    finally:
        for im in images:
            bpy.data.images.remove(im)
        if hasattr(sc, "compositing_node_group") and sc.compositing_node_group is not None:
            bpy.data.node_groups.remove(sc.compositing_node_group)
        bpy.data.scenes.remove(sc)
    return out, seconds
