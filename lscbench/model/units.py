"""Decibel conversions: configuration values are in dBm and dB, the physics uses watts and linear ratios."""

from __future__ import annotations

import numpy as np


def dbm_to_watts(dbm: float) -> float:
    """Power in dBm → watts."""
    return 10.0 ** ((dbm - 30.0) / 10.0)


def db_to_linear(db: float) -> float:
    """Power ratio in dB → linear."""
    return 10.0 ** (db / 10.0)


def linear_to_db(x):
    """Linear power ratio (scalar or array) → dB; zero maps to −inf."""
    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(x)
