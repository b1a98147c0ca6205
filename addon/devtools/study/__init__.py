"""``python3 build.py study``: what accuracy costs in time, measured the same way for every method.

For each scene (default: the bundled ones) the study
1. renders each method at several budgets over K independent seeds (``methods``): our path tracer
   (spp sweep); ReSTIR GI initial-only, temporal-only, spatial-only, spatio-temporal, biased, and
   sweeps of the M cap, neighbours, spatial passes and chains; Cycles at equal time (its time limit);
2. makes references (``references``): our path tracer at high spp, cached with its per-pixel
   variance, given more samples until its standard error is at most 1/10 of the smallest RMSE
   reported; and Cycles at high spp, the correctness check of ours;
3. measures every run (``metrics``): relMSE, its per-pixel variant, mean FLIP, bias^2 and variance
   over the seeds, efficiency 1 / (relMSE x seconds), and for animations the error of every frame.
   Time is the renderer's ``render_seconds`` (export and BVH build apart);
4. writes plots (``plots``), tables, CSV and ``docs/accuracy_vs_time.md`` (``report``).

``--quick`` is the small version the test suite runs.

Import hierarchy, one layer per line, lowest first:

    metrics, methods
    references
    plots, report
    __main__
"""
