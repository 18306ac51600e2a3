"""Hermitian matrices for real-valued conic solvers.

A Hermitian A maps to Ã = [[Re A, −Im A], [Im A, Re A]]: then Re tr(A R) = ½ tr(Ã R̃), and Ã ⪰ 0 iff A ⪰ 0.
"""

from __future__ import annotations

import numpy as np


def real_form(A: np.ndarray) -> np.ndarray:
    """Hermitian (..., N, N) → its real representation (..., 2N, 2N)."""
    top = np.concatenate([A.real, -A.imag], axis=-1)
    bottom = np.concatenate([A.imag, A.real], axis=-1)
    return np.concatenate([top, bottom], axis=-2)


def complex_form(Z: np.ndarray) -> np.ndarray:
    """Real symmetric (..., 2N, 2N) → the Hermitian R of its J-symmetrised part (..., N, N)."""
    n = Z.shape[-1] // 2
    X = 0.5 * (Z[..., :n, :n] + Z[..., n:, n:])
    Y = 0.5 * (Z[..., n:, :n] - Z[..., :n, n:])
    return X + 1j * Y


def psd_part(R: np.ndarray) -> np.ndarray:
    """Project Hermitian matrices (..., N, N) onto the PSD cone: the solver's iterates violate it by ~1e−8,
    which the rank-one recovery would amplify for a UAV whose covariance is nearly zero."""
    R = 0.5 * (R + np.conj(np.swapaxes(R, -1, -2)))
    eigval, eigvec = np.linalg.eigh(R)
    return (eigvec * np.clip(eigval, 0.0, None)[..., None, :]) @ np.conj(np.swapaxes(eigvec, -1, -2))
