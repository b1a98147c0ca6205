"""Developer tools that ``build.py`` runs: the batch renderer, the benchmark, the accuracy-versus-time
study, the features scene's acceptance check, and the bpy helpers and image files they and the tests share.  Not part of the extension
(``build.py package`` ships the add-on's runtime modules only).

Import hierarchy, one layer per line, lowest first (as in the add-on's ``__init__``):

    images
    harness
    batch_render, study, scale
    benchmark, acceptance
"""
