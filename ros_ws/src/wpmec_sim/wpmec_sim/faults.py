"""A lossy, slow link, ROS-free: which messages a fault injector drops and how late it delivers
the others (``fault_injector_node`` applies it to topics; tests and benchmarks use it)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import param


@dataclass(frozen=True)
class FaultParams:
    """What the link does to each message, independently: drop it with probability ``drop``,
    else deliver it ``delay`` + U(0, ``jitter``) seconds late."""
    drop: float = param(0.0, "probability that a message is dropped", ge=0, le=1)
    delay: float = param(0.0, "fixed delay of every delivered message", ge=0, le=60, unit="s")
    jitter: float = param(0.0, "extra delay, uniform in [0, jitter]", ge=0, le=60, unit="s")
    seed: int = param(0, "seed of the drop/delay draws (a run is reproducible)", ge=0,
                      le=2**32 - 1)


class FaultModel:
    def __init__(self, params: FaultParams):
        self.params = params
        self.rng = np.random.default_rng(params.seed)

    def draw(self) -> float | None:
        """None: drop the message; else its delay in seconds."""
        p = self.params
        if p.drop and self.rng.random() < p.drop:
            return None
        return p.delay + (self.rng.random() * p.jitter if p.jitter else 0.0)
