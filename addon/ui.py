"""Render-properties panels (``RESTIR_GI_RENDER_PT_*``) and reuse of Blender's stock panels."""
import bpy

ENGINE = "RESTIR_GI"
# Stock panels that do not apply to this engine (as Cycles excludes them in its ui.get_panels()).
EXCLUDE_PANELS = {"VIEWLAYER_PT_filter", "VIEWLAYER_PT_layer_passes", "RENDER_PT_simplify",
                  "RENDER_PT_freestyle", "MATERIAL_PT_preview"}


class RestirGIButtonsPanel:
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"
    COMPAT_ENGINES = {ENGINE}

    def split_layout(self, decorate: bool = False):
        """The panel's layout with property split on (Blender's render-panel style)."""
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = decorate
        return layout

    @classmethod
    def poll(cls, context):
        return context.engine in cls.COMPAT_ENGINES


class RESTIR_GI_RENDER_PT_sampling(RestirGIButtonsPanel, bpy.types.Panel):
    bl_label = "Sampling"

    def draw(self, context):
        layout = self.split_layout()
        props = context.scene.restir_gi
        layout.prop(props, "integrator")
        layout.prop(props, "samples")
        row = layout.row(align=True)
        row.prop(props, "seed")
        row.prop(props, "use_animated_seed", text="", icon="TIME")


class RESTIR_GI_RENDER_PT_restir(RestirGIButtonsPanel, bpy.types.Panel):
    bl_label = "ReSTIR GI"
    bl_parent_id = "RESTIR_GI_RENDER_PT_sampling"

    @classmethod
    def poll(cls, context):
        return super().poll(context) and context.scene.restir_gi.integrator == "RESTIR"

    def draw(self, context):
        layout = self.split_layout()
        p = context.scene.restir_gi
        col = layout.column(heading="Reuse")
        col.prop(p, "use_temporal")
        sub = col.column()
        sub.active = p.use_temporal
        sub.prop(p, "m_cap")
        sub.prop(p, "max_age")
        sub.prop(p, "refresh")
        if p.refresh == "EVERY_N":
            sub.prop(p, "refresh_period")
        col = layout.column()
        col.prop(p, "spatial_passes")
        col.prop(p, "neighbours")
        col = layout.column(heading="Direct Light")
        col.prop(p, "use_direct_reuse")
        sub = col.column()
        sub.active = p.use_direct_reuse
        sub.prop(p, "direct_candidates")
        sub.prop(p, "direct_spatial_passes")
        col.prop(p, "direct_samples")
        sub = col.column()
        sub.active = not p.use_direct_reuse
        sub.prop(p, "use_adaptive_direct")
        col = layout.column()
        col.prop(p, "unbiased")
        col.prop(p, "boiling_filter")
        col.prop(p, "target")
        col.prop(p, "warmup_frames")
        col.prop(p, "history_dir")


class RESTIR_GI_RENDER_PT_sampling_lights(RestirGIButtonsPanel, bpy.types.Panel):
    """Sampling > Lights, as Cycles: the light tree."""
    bl_label = "Lights"
    bl_parent_id = "RESTIR_GI_RENDER_PT_sampling"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        self.split_layout().prop(context.scene.restir_gi, "use_light_tree")


class RESTIR_GI_RENDER_PT_light_paths(RestirGIButtonsPanel, bpy.types.Panel):
    bl_label = "Light Paths"

    def draw(self, context):
        layout = self.split_layout()
        props = context.scene.restir_gi
        col = layout.column(heading="Max Bounces")
        col.prop(props, "max_bounces", text="Total")
        col.prop(props, "transmission_bounces")
        col.prop(props, "transparent_max_bounces")


class RESTIR_GI_RENDER_PT_light_paths_clamping(RestirGIButtonsPanel, bpy.types.Panel):
    """Light Paths > Clamping, as Cycles: 0 is off.  Off by default here (Cycles clamps indirect
    light at 10) so that an unchanged scene converges to the unclamped reference."""
    bl_label = "Clamping"
    bl_parent_id = "RESTIR_GI_RENDER_PT_light_paths"

    def draw(self, context):
        layout = self.split_layout()
        props = context.scene.restir_gi
        col = layout.column(align=True)
        col.prop(props, "clamp_direct")
        col.prop(props, "clamp_indirect")


class RESTIR_GI_RENDER_PT_light_paths_caustics(RestirGIButtonsPanel, bpy.types.Panel):
    """Light Paths > Caustics, as Cycles (Filter Glossy off by default here; Cycles' default is 1)."""
    bl_label = "Caustics"
    bl_parent_id = "RESTIR_GI_RENDER_PT_light_paths"

    def draw(self, context):
        layout = self.split_layout()
        props = context.scene.restir_gi
        layout.prop(props, "filter_glossy")
        col = layout.column(heading="Caustics", align=True)
        col.prop(props, "caustics_reflective", text="Reflective")
        col.prop(props, "caustics_refractive", text="Refractive")


class RESTIR_GI_VIEW_LAYER_PT_passes_data(RestirGIButtonsPanel, bpy.types.Panel):
    """View Layer > Passes > Data, as Cycles names it (the core passes are always written)."""
    bl_label = "Data"
    bl_context = "view_layer"

    def draw(self, context):
        self.split_layout().prop(context.scene.restir_gi, "use_denoising_passes")


class RESTIR_GI_VIEW_LAYER_PT_passes_light(RestirGIButtonsPanel, bpy.types.Panel):
    """View Layer > Passes > Light, as Cycles draws its Diffuse row (ReSTIR GI writes these)."""
    bl_label = "Light"
    bl_context = "view_layer"

    def draw(self, context):
        col = self.split_layout().column(heading="Diffuse", align=True)
        view_layer = context.view_layer
        col.prop(view_layer, "use_pass_diffuse_direct", text="Direct")
        col.prop(view_layer, "use_pass_diffuse_indirect", text="Indirect")
        col.prop(view_layer, "use_pass_diffuse_color", text="Color")


class RESTIR_GI_RENDER_PT_debug(RestirGIButtonsPanel, bpy.types.Panel):
    bl_label = "Debug"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        self.split_layout(decorate=True).prop(context.scene.restir_gi, "force_all_effects")


def draw_node_surface(layout, id_data, output_type):
    """Show the node tree feeding the output's Surface input, as Cycles' surface panels do."""
    ntree = getattr(id_data, "node_tree", None)
    if ntree is None:
        layout.label(text="No node tree: the viewport colour is used")
        return
    out = ntree.get_output_node("CYCLES") or ntree.get_output_node("ALL")
    if out is None:
        layout.label(text="No output node")
        return
    layout.template_node_view(ntree, out, out.inputs["Surface"])


class RestirGISurfacePanel(RestirGIButtonsPanel):
    """The Surface panel of a material or world (bl_context names the data it shows)."""
    bl_label = "Surface"

    @classmethod
    def poll(cls, context):
        return super().poll(context) and getattr(context, cls.bl_context) is not None


class RESTIR_GI_MATERIAL_PT_surface(RestirGISurfacePanel, bpy.types.Panel):
    bl_context = "material"

    def draw(self, context):
        draw_node_surface(self.layout, context.material, "material")


class RESTIR_GI_WORLD_PT_surface(RestirGISurfacePanel, bpy.types.Panel):
    bl_context = "world"

    def draw(self, context):
        world = context.world
        if getattr(world, "node_tree", None) is None:
            self.layout.prop(world, "color")
        else:
            draw_node_surface(self.layout, world, "world")


classes = (RESTIR_GI_RENDER_PT_sampling, RESTIR_GI_RENDER_PT_restir, RESTIR_GI_RENDER_PT_sampling_lights,
           RESTIR_GI_RENDER_PT_light_paths,
           RESTIR_GI_RENDER_PT_light_paths_clamping, RESTIR_GI_RENDER_PT_light_paths_caustics,
           RESTIR_GI_VIEW_LAYER_PT_passes_data, RESTIR_GI_VIEW_LAYER_PT_passes_light, RESTIR_GI_RENDER_PT_debug,
           RESTIR_GI_MATERIAL_PT_surface, RESTIR_GI_WORLD_PT_surface)


def stock_panels():
    """Blender panels tagged for BLENDER_RENDER that we reuse (the RenderEngine API example's recipe)."""
    for panel in bpy.types.Panel.__subclasses__():
        engines = getattr(panel, "COMPAT_ENGINES", None)
        if engines is not None and "BLENDER_RENDER" in engines and panel.__name__ not in EXCLUDE_PANELS:
            yield panel


def register():
    for panel in stock_panels():
        panel.COMPAT_ENGINES.add(ENGINE)


def unregister():
    for panel in stock_panels():
        panel.COMPAT_ENGINES.discard(ENGINE)
