"""Seeded random streams and the sensor models (noisy force sensor, quantising encoder)."""

from __future__ import annotations

import math
import zlib

import numpy as np


def participant_rng(seed: int, name: str, stream: str = "") -> np.random.Generator:
    """A Generator determined by the experiment seed, the participant name and a stream label.

    Seeding from (seed, crc32(name), crc32(stream)) rather than from a global generator is
    what makes an in-process run and a distributed run draw the very same numbers: no draw
    depends on which other participant happened to be built first in the same process.
    """
    words = [int(seed) & 0xFFFFFFFF, zlib.crc32(name.encode())]
    if stream:
        words.append(zlib.crc32(stream.encode()))
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(words)))


class NoisyForceSensor:
    """A force sensor reading: the true force plus zero-mean Gaussian noise per axis (N).

    The noise is white at the step rate; ``std = 0`` gives the exact force, which is what a
    test of the law against its formula wants.
    """

    def __init__(self, std: float, rng: np.random.Generator) -> None:
        if not (std >= 0.0 and math.isfinite(std)):
            raise ValueError(f"noise std must be finite and >= 0, got {std!r}")
        self.std = float(std)
        self.rng = rng

    def read(self, force: np.ndarray) -> np.ndarray:
        if self.std == 0.0:
            return np.array(force, dtype=np.float64)
        return force + self.rng.normal(0.0, self.std, size=3)


class QuantisingEncoder:
    """An absolute encoder of ``bits`` per turn: the angle rounded to 2π / 2^bits rad."""

    def __init__(self, bits: int) -> None:
        if isinstance(bits, bool) or not isinstance(bits, int) or not 1 <= bits <= 32:
            raise ValueError(f"bits must be an integer in 1..32, got {bits!r}")
        self.bits = bits
        self.resolution = 2.0 * math.pi / (1 << bits)

    def read(self, angle: float) -> float:
        return round(angle / self.resolution) * self.resolution
