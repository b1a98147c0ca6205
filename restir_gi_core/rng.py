"""Deterministic random streams keyed by (seed, frame, sample, bounce, purpose).

Every stage draws from its own stream, so a stage that is switched off (the effects plan) does not
shift the random numbers of any other stage: forcing every effect on reproduces the image exactly.
"""
from __future__ import annotations

import numpy as np

PURPOSES = {name: i for i, name in enumerate((
    "pixel_jitter", "bsdf", "light_select", "light_sample", "russian_roulette", "restir_initial",
    "restir_temporal", "restir_spatial", "restir_select", "misc"))}


def frame_seed(seed: int, frame: int, animated: bool) -> int:
    """Cycles' use_animated_seed: a different pattern every frame, derived from (seed, frame)."""
    if not animated:
        return int(seed) & 0xFFFFFFFF
    return int(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(frame) & 0xFFFFFFFF]).generate_state(1)[0])


class SampleRng:
    """The random streams of one sample (one path per pixel) of one frame."""

    def __init__(self, seed: int, sample: int):
        self.seed = int(seed) & 0xFFFFFFFF
        self.sample = int(sample)

    def stream(self, purpose: str, bounce: int = 0) -> np.random.Generator:
        key = [self.seed, self.sample & 0xFFFFFFFF, int(bounce), PURPOSES[purpose]]
        return np.random.Generator(np.random.PCG64(np.random.SeedSequence(key)))

    def uniform(self, purpose: str, bounce: int, shape) -> np.ndarray:
        """float32 uniforms in [0, 1)."""
        return self.stream(purpose, bounce).random(shape, dtype=np.float32)
