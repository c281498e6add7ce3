"""Simulated sensor grades shared by the estimator and calibration benchmarks.

`draw_sensor(rng)` draws the noise parameters of one gyro, in deg/s, from consumer MEMS to
tactical grade. Each datasheet quantity is log-uniform and independent of the others, so the
distribution is a product of log-uniform boxes (a calibration study can use it as its prior):

    ARW               0.05 - 1     deg/sqrt(h)      N = ARW / 60                  (always)
    bias instability  0.5  - 20    deg/h            B = BI / 3600 / 0.664         (always;
                                                    the ADEV-floor convention)
    RRW               1    - 50    deg/h/sqrt(h)    K = RRW / 216000              (always)
    quantization      0.05 - 5     arcsec           Q = q / 3600                  (half of them)
    rate ramp         1    - 100   deg/h^2          R = r / 3600^2                (half of them)

The quantization range is what 16-bit rate outputs at 100 Hz give (LSB * dt / sqrt(12)); the
ramp range goes from invisible in an hour to dominating the last octaves. `dominates` says
which terms are the largest part of the eq. (14) AVAR at some observed tau: the datasets on
which a method can be asked to recover that term.
"""

from __future__ import annotations

import math

import numpy as np

from noisefit import theory
from noisefit.params import BI_FACTOR, NAMES, NoiseParams

DT = 0.01          # s, 100 Hz
DURATION = 3600.0  # s, one hour
N_SAMPLES = int(round(DURATION / DT))
UNITS = "deg/s"

#: name -> (low, high) in deg/s units (Q deg, N deg/sqrt(s), B deg/s, K deg/s/sqrt(s), R deg/s^2)
BOUNDS = {
    "Q": (0.05 / 3600, 5.0 / 3600),
    "N": (0.05 / 60, 1.0 / 60),
    "B": (0.5 / 3600 / BI_FACTOR, 20.0 / 3600 / BI_FACTOR),
    "K": (1.0 / 216000, 50.0 / 216000),
    "R": (1.0 / 3600**2, 100.0 / 3600**2),
}
#: probability that a drawn sensor has the term at all (otherwise it is 0)
PRESENT = {"Q": 0.5, "N": 1.0, "B": 1.0, "K": 1.0, "R": 0.5}


def draw_sensor(rng: np.random.Generator) -> NoiseParams:
    """One sensor's NoiseParams in deg/s units (see the module docstring for the ranges)."""
    values = {}
    for name in NAMES:
        lo, hi = BOUNDS[name]
        u = rng.uniform(math.log10(lo), math.log10(hi))
        present = rng.uniform() < PRESENT[name]
        values[name] = 10.0**u if present else 0.0
    return NoiseParams(**values)


def dominates(params: NoiseParams, tau, *, share: float = 0.5) -> dict[str, bool]:
    """name -> whether that term is at least `share` of the eq. (14) AVAR at some tau in `tau` (s)."""
    comp = {n: np.asarray(v) for n, v in theory.component_avar(params, np.asarray(tau)).items()}
    total = sum(comp.values())
    return {n: bool(np.any(comp[n] >= share * total)) for n in NAMES}
