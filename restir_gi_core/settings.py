"""Render settings shared by the add-on, ``build.py render`` and the tests."""
from __future__ import annotations

from dataclasses import asdict, dataclass

INTEGRATORS = ("pt", "restir")
REFRESH_POLICIES = ("every_frame", "every_n", "never")
TARGETS = ("brdf", "radiance")


@dataclass
class RenderSettings:
    width: int = 640
    height: int = 360
    samples: int = 16
    seed: int = 0
    animated_seed: bool = True      # Cycles' use_animated_seed: a new pattern every frame
    max_bounces: int = 4
    transparent_max_bounces: int = 8   # Cycles' transparent_max_bounces: surfaces a path or shadow ray passes
    transmission_bounces: int = 12     # Cycles' transmission_bounces: refractions a path may take
    # Cycles' firefly controls, off by default so that a scene converges to the unclamped reference
    # (Cycles' own defaults: caustics on, Clamp Direct 0, Clamp Indirect 10, Filter Glossy 1).
    caustics_reflective: bool = True   # glossy reflection seen through a diffuse bounce
    caustics_refractive: bool = True   # refraction seen through a diffuse bounce
    light_tree: bool = True            # Cycles' use_light_tree: choose among many lights by a light tree
    clamp_direct: float = 0.0          # Cycles' sample_clamp_direct (0: off)
    clamp_indirect: float = 0.0        # Cycles' sample_clamp_indirect (0: off)
    filter_glossy: float = 0.0         # Cycles' blur_glossy (0: off)
    integrator: str = "pt"
    threads: int = 0                # 0 = all cores (at most 2 help embreex here)
    force_all_effects: bool = False
    force_effects: tuple = ()       # names of single effects to force on (the study's per-effect costs)
    film_transparent: bool = False
    denoising_passes: bool = False  # Denoising Normal and Denoising Albedo (denoising.py), for the Denoise node
    # Diffuse Direct, Diffuse Indirect and Diffuse Color (ReSTIR only; Cycles' View Layer > Passes >
    # Light > Diffuse).  Off, as in Cycles, they cost nothing: their colour rebuilds the BSDF at every
    # direct-light path's first hit.
    light_passes: bool = False
    pixel_aspect: float = 1.0
    # ReSTIR GI (restir_gi.py); samples = independent reservoir chains per pixel
    restir_temporal: bool = True         # reuse across the frames of an animation
    # Two passes: lower error per second than one on the bundled indirect-lit scenes (README, Speed)
    restir_spatial_passes: int = 2
    restir_neighbours: int = 5
    # Initial spatial radius, a fraction of the larger image side.  0.025 (4 px at 160x90) measured a
    # lower error than 0.05 on the Cornell box and many lights at the same time, and the same on the
    # other scenes, at 160x90 and 320x180; 0.05 beat 0.1 (README: the study's "radius 0.05" row).
    restir_radius: float = 0.025
    restir_m_cap: int = 20               # temporal confidence cap
    restir_max_age: int = 30             # frames a sample may live
    restir_unbiased: bool = True         # pairwise MIS + visibility rays; False = 1/M, no rays
    restir_refresh: str = "every_frame"  # L_o of reused samples: every_frame, every_n, never
    restir_refresh_period: int = 6       # for every_n (the paper validates every 6th frame)
    restir_target: str = "brdf"          # brdf: |f cos L_o| (RGB norm, shift.py); radiance: |L_o| (Eq. 10)
    restir_direct_samples: int = 4       # camera paths per chain for direct light (without ReSTIR DI)
    # 2 to 16 times as many direct-light paths where they varied most in the previous frame
    # (direct_allocation.py)
    restir_adaptive_direct: bool = True
    restir_boiling_filter: float = 0.0   # RTXDI's boiling filter strength, 0 = off (boiling_filter.py)
    # ReSTIR DI (restir_di.py): direct light resampled from light-sample candidates, reused spatially
    restir_di: bool = False
    restir_di_candidates: int = 4        # light samples per pixel and chain (4 vs 8: README, ReSTIR DI)
    restir_di_spatial_passes: int = 0     # measured to add error on the bundled scenes, or nothing (README)
    # Skip the temporal replays that cannot differ (path_record.py); off replays every suffix (for tests).
    restir_skip_unchanged_replays: bool = True

    def validate(self):
        if self.width < 1 or self.height < 1:
            raise ValueError(f"resolution must be positive, got {self.width}x{self.height}")
        if self.samples < 1:
            raise ValueError(f"samples must be at least 1, got {self.samples}")
        if min(self.max_bounces, self.transparent_max_bounces, self.transmission_bounces) < 0:
            raise ValueError(f"max bounces must be 0 or more, got {self.max_bounces}, {self.transparent_max_bounces}, "
                             f"{self.transmission_bounces}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {self.integrator!r}")
        if self.restir_refresh not in REFRESH_POLICIES:
            raise ValueError(f"refresh policy must be one of {REFRESH_POLICIES}, got {self.restir_refresh!r}")
        if min(self.clamp_direct, self.clamp_indirect, self.filter_glossy) < 0:
            raise ValueError("clamps and Filter Glossy must be 0 (off) or more")
        if self.restir_target not in TARGETS:
            raise ValueError(f"target must be one of {TARGETS}, got {self.restir_target!r}")
        if self.restir_spatial_passes < 0 or self.restir_neighbours < 0 or self.restir_m_cap < 1:
            raise ValueError("spatial passes and neighbours must be >= 0 and the M cap >= 1")
        if self.restir_refresh_period < 1 or self.restir_max_age < 1 or self.restir_direct_samples < 1:
            raise ValueError("the refresh period, the age limit and the direct light samples must be >= 1")
        if not 0.0 <= self.restir_boiling_filter <= 1.0:
            raise ValueError(f"the boiling filter strength must be in [0, 1], got {self.restir_boiling_filter}")
        if self.restir_di_candidates < 1 or self.restir_di_spatial_passes < 0:
            raise ValueError("ReSTIR DI needs at least 1 candidate and 0 or more spatial passes")
        return self

    def history_key(self) -> tuple:
        """Settings that must match for reservoirs of one frame to be reused on the next."""
        # restir_direct_samples: with several, light through a specular x_s stays out of the
        # reservoirs (restir_gi.initial_candidates); with one, it is in them.
        return (self.width, self.height, self.samples, self.max_bounces, self.restir_unbiased, self.restir_target,
                self.pixel_aspect, self.transparent_max_bounces, self.transmission_bounces, self.restir_direct_samples)

    def as_dict(self) -> dict:
        return asdict(self)
