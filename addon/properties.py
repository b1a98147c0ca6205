"""Settings stored in the .blend: ``scene.restir_gi`` (a PropertyGroup, Cycles-style)."""
import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty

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
    integrator: EnumProperty(name="Integrator", items=INTEGRATOR_ITEMS, default="PT")
    force_all_effects: BoolProperty(
        name="Force All Effects",
        description="Run every stage even if the scene does not need it (debugging; the image stays the same)",
        default=False)

    @classmethod
    def register(cls):
        bpy.types.Scene.restir_gi = bpy.props.PointerProperty(type=cls, name="ReSTIR GI Settings")

    @classmethod
    def unregister(cls):
        del bpy.types.Scene.restir_gi


def to_render_settings(props, width, height, film_transparent=False):
    from ._core import core
    return core.RenderSettings(width=width, height=height, samples=props.samples, seed=props.seed,
                               animated_seed=props.use_animated_seed, max_bounces=props.max_bounces,
                               integrator=props.integrator.lower(), force_all_effects=props.force_all_effects,
                               film_transparent=film_transparent)


classes = (RestirGISceneSettings,)
