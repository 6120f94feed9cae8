"""The library's own floating-point error state.

NumPy's error state (``np.errstate``, ``np.seterr``) belongs to the caller, and the library must
not depend on it: under ``np.errstate(all="raise")`` a gradual underflow such as ``exp(-800)``
(a weight that is exactly 0, by design) would raise, and under ``all="ignore"`` a real bug would
pass silently. Every public computing function is therefore wrapped in :func:`own_errstate`,
which runs it under NumPy's *default* state: divide, overflow and invalid warn, underflow is
ignored. The test suite turns warnings into errors (``filterwarnings = error``), so no accepted
input may reach a warning: an underflow is the one event the arithmetic expects, and it is never
an error. Worker threads start from NumPy's default state too (it is a context variable that new
threads do not inherit), the same state. Tested in ``tests/test_params_contract.py``.
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["own_errstate", "NUMPY_DEFAULTS"]

#: NumPy's default error state (``np.geterr()`` in a fresh interpreter).
NUMPY_DEFAULTS = {"divide": "warn", "over": "warn", "under": "ignore", "invalid": "warn"}


def own_errstate(fn):
    """Decorator: run ``fn`` under :data:`NUMPY_DEFAULTS`, whatever the caller's ``np.errstate``."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with np.errstate(**NUMPY_DEFAULTS):
            return fn(*args, **kwargs)

    return wrapper
