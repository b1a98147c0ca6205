"""Render settings shared by the add-on, ``build.py render`` and the tests."""
from __future__ import annotations

from dataclasses import asdict, dataclass

INTEGRATORS = ("pt", "restir")


@dataclass
class RenderSettings:
    width: int = 640
    height: int = 360
    samples: int = 16
    seed: int = 0
    animated_seed: bool = True      # Cycles' use_animated_seed: a new pattern every frame
    max_bounces: int = 4
    integrator: str = "pt"
    threads: int = 0                # 0 = all cores (at most 2 help embreex here)
    force_all_effects: bool = False
    film_transparent: bool = False
    pixel_aspect: float = 1.0

    def validate(self):
        if self.width < 1 or self.height < 1:
            raise ValueError(f"resolution must be positive, got {self.width}x{self.height}")
        if self.samples < 1:
            raise ValueError(f"samples must be at least 1, got {self.samples}")
        if self.max_bounces < 0:
            raise ValueError(f"max bounces must be 0 or more, got {self.max_bounces}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {self.integrator!r}")
        return self

    def as_dict(self) -> dict:
        return asdict(self)
