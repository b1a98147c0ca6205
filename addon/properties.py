"""Settings stored in the .blend: ``scene.restir_gi`` (a PropertyGroup, Cycles-style)."""
import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ._core import core

# Explicit item numbers so the enum can be reordered later without breaking saved files.
INTEGRATOR_ITEMS = (
    ("PT", "Path Tracing", "Unidirectional path tracer with next-event estimation and MIS", 0),
    ("RESTIR", "ReSTIR GI", "Path resampling across pixels and animation frames", 1),
)


class RestirGISceneSettings(bpy.types.PropertyGroup):
    samples: IntProperty(name="Samples", description="Samples per pixel (paths or reservoir chains)",
                         default=16, min=1, soft_max=4096)
    seed: IntProperty(name="Seed", description="Seed of the random patterns", default=0, min=0)
    use_animated_seed: BoolProperty(name="Animated Seed",
                                    description="Use a different seed for each frame (as Cycles does)",
                                    default=True)
    max_bounces: IntProperty(name="Max Bounces", description="Total maximum number of bounces",
                             default=4, min=0, max=1024)
    transparent_max_bounces: IntProperty(
        name="Transparent", description="Maximum number of transparent surfaces a path or shadow ray passes "
                                        "(Cycles' default 8)", default=8, min=0, max=1024)
    transmission_bounces: IntProperty(
        name="Transmission", description="Maximum number of refractions a path takes (Cycles' default 12)",
        default=12, min=0, max=1024)
    caustics_reflective: BoolProperty(
        name="Reflective Caustics", default=True,
        description="Use reflective caustics, resulting in a brighter image (more noise but added realism)")
    caustics_refractive: BoolProperty(
        name="Refractive Caustics", default=True,
        description="Use refractive caustics, resulting in a brighter image (more noise but added realism)")
    use_light_tree: BoolProperty(
        name="Light Tree", default=True,
        description="Sample multiple lights more efficiently based on estimated contribution at every shading "
                    "point (as Cycles' Light Tree)")
    clamp_direct: FloatProperty(
        name="Direct Light", default=0.0, min=0.0, soft_max=100.0,
        description="If non-zero, the maximum value for a direct sample, higher values are clamped to it "
                    "(as Cycles; 0 = off, Cycles' default too).  Clamping trades energy for less noise")
    clamp_indirect: FloatProperty(
        name="Indirect Light", default=0.0, min=0.0, soft_max=100.0,
        description="If non-zero, the maximum value for an indirect sample, higher values are clamped to it "
                    "(as Cycles; 0 = off here, where Cycles' default is 10, so scenes converge unclamped)")
    filter_glossy: FloatProperty(
        name="Filter Glossy", default=0.0, min=0.0, soft_max=10.0,
        description="Adaptively blur glossy shaders after blurry bounces, to reduce noise at the cost of "
                    "accuracy (as Cycles; 0 = off here, where Cycles' default is 1)")
    integrator: EnumProperty(name="Integrator", items=INTEGRATOR_ITEMS, default="RESTIR")
    # ReSTIR GI
    use_temporal: BoolProperty(name="Temporal Reuse", default=True,
                               description="Reuse reservoirs from the previous frame of an animation")
    spatial_passes: IntProperty(name="Spatial Passes", default=2, min=0, max=8,
                                description="Spatial resampling passes per frame")
    neighbours: IntProperty(name="Neighbours", default=5, min=0, max=32,
                            description="Neighbouring pixels resampled per spatial pass")
    m_cap: IntProperty(name="History Cap", default=20, min=1, max=1000,
                       description="Confidence (M) cap of the temporal history")
    max_age: IntProperty(name="Max Sample Age", default=30, min=1, max=1000,
                         description="Frames after which a pixel's history restarts")
    unbiased: BoolProperty(name="Unbiased", default=True,
                           description="Pairwise MIS with visibility rays; off: faster 1/M normalisation, slightly biased")
    refresh: EnumProperty(name="Refresh", default="EVERY_FRAME", items=(
        ("EVERY_FRAME", "Every Frame", "Replay the radiance of reused samples whenever the scene changed", 0),
        ("EVERY_N", "Every N Frames", "Replay every N frames (the paper validates every 6th)", 1),
        ("NEVER", "Never", "Keep stored radiance (the paper's behaviour; lags when lights change)", 2)))
    refresh_period: IntProperty(name="Refresh Period", default=6, min=1, max=100)
    target: EnumProperty(name="Target", default="BRDF", items=(
        ("BRDF", "Radiance x BSDF", "|f cos L_o|, the norm of its RGB: best for each pixel", 0),
        ("RADIANCE", "Radiance", "|L_o|, the paper's Eq. 10: reuses better across different normals", 1)))
    direct_samples: IntProperty(name="Direct Light Samples", default=4, min=1, max=64,
                                description="Camera samples per chain for direct light, each with one light "
                                            "sample (ReSTIR GI resamples indirect light only)")
    use_adaptive_direct: BoolProperty(
        name="Adaptive Direct Light", default=True,
        description="Trace 2 to 16 times as many direct-light samples in the pixels where they varied most "
                    "in the previous frame (edges of sunlit patches, lights and sharp shadows); stays unbiased")
    use_direct_reuse: BoolProperty(
        name="Resample Direct Light", default=False,
        description="ReSTIR DI: choose each pixel's light sample among several candidates by its "
                    "unshadowed contribution and reuse it from neighbouring pixels (diffuse and rough surfaces)")
    direct_candidates: IntProperty(name="Light Candidates", default=4, min=1, max=64,
                                   description="Light samples per pixel and chain that ReSTIR DI chooses from")
    direct_spatial_passes: IntProperty(name="Direct Spatial Passes", default=0, min=0, max=8,
                                       description="Spatial reuse passes of the direct-light reservoirs")
    boiling_filter: FloatProperty(
        name="Boiling Filter", default=0.0, min=0.0, max=1.0, subtype="FACTOR",
        description="Drop reservoirs far brighter than their 16x16 neighbourhood before they are reused "
                    "(RTXDI's boiling filter; 0 = off, RTXDI uses 0.2). Removes spreading fireflies at the cost of some energy")
    warmup_frames: IntProperty(name="Warm-up Frames", default=0, min=0, max=100,
                               description="Render this many preceding frames without output first, to build history")
    history_dir: StringProperty(name="History Cache", subtype="DIR_PATH", default="",
                                description="Folder to keep reservoir history in between runs (empty: memory only)")
    use_denoising_passes: BoolProperty(
        name="Denoising Data", default=False,
        description="Write the Denoising Normal and Denoising Albedo passes, for the compositor's Denoise node")
    force_all_effects: BoolProperty(
        name="Force All Effects",
        description="Run every stage even if the scene does not need it (debugging; the image stays the same)",
        default=False)



def to_render_settings(props, width, height, film_transparent=False, light_passes=False):
    """The core's RenderSettings from scene.restir_gi (the only place the two are mapped);
    light_passes: the view layer enables a Diffuse Light pass (passes.light_passes)."""
    return core.RenderSettings(width=width, height=height, samples=props.samples, seed=props.seed,
                               animated_seed=props.use_animated_seed, max_bounces=props.max_bounces,
                               transparent_max_bounces=props.transparent_max_bounces,
                               transmission_bounces=props.transmission_bounces,
                               caustics_reflective=props.caustics_reflective,
                               caustics_refractive=props.caustics_refractive, clamp_direct=props.clamp_direct,
                               light_tree=props.use_light_tree,
                               clamp_indirect=props.clamp_indirect, filter_glossy=props.filter_glossy,
                               integrator=props.integrator.lower(), force_all_effects=props.force_all_effects,
                               film_transparent=film_transparent, restir_temporal=props.use_temporal,
                               restir_spatial_passes=props.spatial_passes, restir_neighbours=props.neighbours,
                               restir_m_cap=props.m_cap, restir_max_age=props.max_age, restir_unbiased=props.unbiased,
                               restir_refresh=props.refresh.lower(), restir_refresh_period=props.refresh_period,
                               restir_target=props.target.lower(), restir_direct_samples=props.direct_samples,
                               restir_adaptive_direct=props.use_adaptive_direct,
                               restir_di=props.use_direct_reuse, restir_di_candidates=props.direct_candidates,
                               restir_di_spatial_passes=props.direct_spatial_passes,
                               restir_boiling_filter=props.boiling_filter,
                               denoising_passes=props.use_denoising_passes, light_passes=light_passes)


classes = (RestirGISceneSettings,)


def register():
    """Attach the settings to every scene, once their class is registered.  Not from the class's own
    register() classmethod, as Cycles does: with that, Blender 4.2 keeps a Python class alive past
    the interpreter's end and its exit handlers crash in bpy_class_free (segmentation fault at exit)."""
    bpy.types.Scene.restir_gi = bpy.props.PointerProperty(type=RestirGISceneSettings, name="ReSTIR GI Settings")


def unregister():
    del bpy.types.Scene.restir_gi
