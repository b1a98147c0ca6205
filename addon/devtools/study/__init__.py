"""``python3 build.py study``: what accuracy costs in time, measured the same way for every method.

For each scene (default: the bundled ones, many_lights included) the study
1. renders each method at several budgets over K independent seeds (``methods``): our path tracer
   (spp sweep); ReSTIR GI with and without ReSTIR DI and GI reuse (ReSTIR GI, ReSTIR DI + GI,
   ReSTIR DI only, initial only = no reuse), temporal-only, spatial-only, biased, and (full size)
   an M cap and a spatial-pass variant; Cycles at equal time (its time limit); and denoised at equal
   time: ReSTIR GI + OIDN (our last frame through Blender's Denoise node on our Denoising Albedo /
   Normal, ``denoise``) and Cycles + OIDN (Cycles' own denoiser on the equal-time samples), the
   denoise time counted in their seconds;
2. makes references (``references``): our path tracer at high spp, cached with its per-pixel
   variance, given more samples until its standard error is at most 1/10 of the smallest RMSE
   reported (denoised runs apart); and Cycles at high spp, the correctness check of ours;
3. measures every run (``metrics``): relMSE, its per-pixel variant, mean FLIP, bias^2 and variance
   over the seeds, efficiency 1 / (relMSE x seconds), the equal-sample ratio relMSE(path tracing
   1 spp) / relMSE for ReSTIR with one chain per pixel, and ReSTIR GI's error (against equal-time
   path tracing) on the 1st, 2nd, 4th, ... and last frame of the range.  Time is the renderer's
   ``render_seconds`` (export and BVH build apart), plus the denoise for the denoised rows;
4. writes plots (``plots``), tables, CSV and ``docs/accuracy_vs_time.md`` (``report``).

Defaults: 160x90, frames 1-8, 3 seeds, path tracing 1-16 spp, all five bundled scenes.  The cost
is set by the references (our reference needs ~100x the samples of the most accurate run), so to
keep the full study near 45-50 minutes on two cores (measured at 160x90 with one seed and 256-spp
per-frame references: cornell_box 240 s, many_lights 684 s, 60 % of it the reference) the spp sweep stops at 16, of the M cap /
neighbour / spatial-pass / chain sweeps only M cap 5, 1 spatial pass (the default is 2), 8 and 1 direct-light paths (the
default is 4; 1 is the control of ReSTIR DI + GI) and the spatial radius 0.05 (the default is 0.025) remain, the per-frame
errors take the 1st, 2nd, 4th, ... and last frame against 128-spp references, and the Cycles
check uses 1024 spp.  ``--quick`` (what the test suite runs) is 48x27, frames 1-4, 1-8 spp, the
Cornell box and the animation, every ReSTIR row but the sweeps.

Import hierarchy, one layer per line, lowest first:

    metrics, methods, denoise
    references
    plots, report
    __main__
"""
