"""One physics on two backends (architecture.md): every model function takes the array namespace of its inputs.

Numpy arrays give numpy results, torch tensors give torch results that carry gradients; plain data (lists,
tuples, Python numbers) is read as numpy. Mixing backends in one call is an error of array-api-compat.
"""

from __future__ import annotations

from typing import Any

import array_api_compat
import numpy as np

# numpy 2.1 and later implement the array API standard themselves: their functions, without array-api-compat's
# per-call wrappers, keep the env's per-slot loop as fast as it was in plain numpy.
numpy_namespace = np

# What reads as numpy without asking array-api-compat: the harness's hot loops pass only these.
_NUMPY_OR_PLAIN = (np.ndarray, np.generic, int, float, complex, list, tuple)


def namespace(*values: Any):
    """The array namespace of the array-valued arguments; numpy's when none is an array."""
    for v in values:
        if not isinstance(v, _NUMPY_OR_PLAIN):
            break
    else:
        return numpy_namespace
    arrays = [v for v in values if array_api_compat.is_array_api_obj(v)]
    return array_api_compat.array_namespace(*arrays) if arrays else numpy_namespace


def as_real(xp, value: Any, like: Any = None):
    """``value`` as a float64 array of ``xp``, on the device of ``like`` when it is an array."""
    if array_api_compat.is_array_api_obj(value) and value.dtype == xp.float64:
        return value
    device = array_api_compat.device(like) if array_api_compat.is_array_api_obj(like) else None
    return xp.asarray(value, dtype=xp.float64, device=device)


def array_device(x: Any):
    """The device of array ``x`` (``"cpu"`` for numpy)."""
    return array_api_compat.device(x)
