"""Shared helpers of the instrument tests."""

from __future__ import annotations

import numpy as np
from sim.instrument import InstrumentConfig, VirtualInstrument


class ConstantBRDF:
    """A test sample: f_r = value above the horizon (any object with eval works)."""

    is_delta = False

    def __init__(self, value: float, channels: int = 1) -> None:
        self.value = value
        self.channels = channels

    def eval(self, wi, wo):
        wi, wo = np.asarray(wi), np.asarray(wo)
        up = (wi[..., 2] > 0) & (wo[..., 2] > 0)
        return np.where(up[..., None], self.value, 0.0) * np.ones(self.channels)


def ready(sample, config: InstrumentConfig | None = None, seed: int = 0, warm: float = 0.0) -> VirtualInstrument:
    """A homed instrument with the lamp on and the shutter open."""
    inst = VirtualInstrument(sample, config, seed=seed)
    inst.home()
    inst.wait()
    inst.set_lamp(True)
    inst.set_shutter(True)
    inst.advance(warm)
    return inst
