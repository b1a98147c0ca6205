"""Developer tools that ``build.py`` runs: the batch renderer, the benchmark, the accuracy-versus-time
study, the features scene's acceptance check, the render-farm jobs (``farm_job``: an OpenJD template
and a Flamenco job type from ``farm_templates/``), their chunk-boundary measurement
(``farm_quality``), Blender's command line in bpy (``blender_cli``), and the bpy helpers and image
files they and the tests share.  Not part of the extension
(``build.py package`` ships the add-on's runtime modules only).

Import hierarchy, one layer per line, lowest first (as in the add-on's ``__init__``):

    images, farm_job
    harness
    batch_render, study, scale, blender_cli
    benchmark, acceptance, farm_quality
"""
