"""One place for the checks at the library's boundary.

Every function raises ``ValueError`` whose message starts with the parameter's name, so the
command line can print it as its one line (exit 2, ``docs/stability.md``). In the manner of
scikit-image's ``_supported_float_type`` and ``check_nD``: the working dtype is decided in one
place (:func:`float_dtype`, :func:`working_dtype`) and images are checked in one place
(:func:`real_image`).

* :func:`number` - a real number (not a bool, not a string), finite unless ``allow_inf``, in bounds;
* :func:`integer` - an integer (an integral float such as ``6.0`` or ``1e6`` is accepted, ``6.5``
  is not), in bounds;
* :func:`choice` - one of a tuple of strings;
* :func:`boolean` - a bool (or NumPy bool);
* :func:`is_real_dtype` / :func:`real_image` - real floating or integer arrays of a given rank;
* :func:`float_dtype` - float32 or float64, nothing else.

Conventions (dtypes, shapes): ``docs/conventions.md``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["number", "integer", "choice", "boolean", "is_real_dtype", "float_dtype", "working_dtype", "real_image"]


def _bound(x) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def number(name, value, *, lo=None, hi=None, lo_open=False, hi_open=False, allow_inf=False) -> float:
    """``value`` as a float, checked: a real number (bools and strings are refused), finite unless
    ``allow_inf`` (NaN never), within ``[lo, hi]`` (``lo_open``/``hi_open``: the bound excluded)."""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        v = float(value)
    except OverflowError:  # an int beyond float64's range (e.g. a 400-digit JSON integer)
        v = math.inf if value > 0 else -math.inf
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {_short(value)}") from None
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ValueError(f"{name} must be finite, got {_short(value)}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ValueError(f"{name} must be {'>' if lo_open else '>='} {_bound(lo)}, got {_short(value)}")
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise ValueError(f"{name} must be {'<' if hi_open else '<='} {_bound(hi)}, got {_short(value)}")
    return v


def integer(name, value, *, lo=1, hi=None) -> int:
    """``value`` as an int, checked: an integer or an integral float (``6.0``, ``1e6``), not a bool,
    within ``[lo, hi]``."""
    span = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
    given = value
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        if isinstance(value, (float, np.floating)) and math.isfinite(value) and float(value).is_integer():
            value = int(value)
        else:
            raise ValueError(f"{name} must be an integer {span}, got {_short(given)}")
    if value < lo or (hi is not None and value > hi):
        raise ValueError(f"{name} must be an integer {span}, got {_short(given)}")
    return int(value)


def choice(name, value, choices) -> str:
    """``value`` if it is one of ``choices`` (strings), else ``ValueError`` listing them."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, choices))}, got {_short(value)}")
    return value


def boolean(name, value) -> bool:
    """``value`` as a bool: ``True``/``False`` or a NumPy bool, nothing else (not 0/1, not strings)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be a bool, got {_short(value)}")
    return bool(value)


def _short(value) -> str:
    """``repr(value)``, cut to 60 characters (a 5,000-digit integer must not fill the message)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**40:
        # (str() of an int over 4300 digits raises ValueError: count the digits from the bit length)
        return f"an integer of about {int(abs(value).bit_length() * math.log10(2)) + 1} digits"
    r = repr(value)
    return r if len(r) <= 60 else r[:57] + "..."


def is_real_dtype(dtype) -> bool:
    """True for real floating or integer dtypes (not bool, complex, strings or objects): what every image input accepts."""
    dtype = np.dtype(dtype)
    return bool(np.issubdtype(dtype, np.floating) or np.issubdtype(dtype, np.integer))


def float_dtype(dtype, name: str = "dtype") -> np.dtype:
    """``dtype`` as ``np.dtype``, which must be float32 or float64 (the two working dtypes)."""
    try:
        dt = np.dtype(dtype)
    except TypeError:
        raise ValueError(f"{name} must be float32 or float64, got {dtype!r}") from None
    if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"{name} must be float32 or float64, got {dt}")
    return dt


def working_dtype(input_dtype, dtype=None, name: str = "dtype") -> np.dtype:
    """The working dtype: ``dtype`` if given (float32 or float64), else from the input's dtype
    (float16 and float32 work in float32, longer floats in float64, integers and bools in float64)."""
    if dtype is not None:
        return float_dtype(dtype, name)
    input_dtype = np.dtype(input_dtype)
    if input_dtype.kind == "f":
        # float16 works in float32 (too little range for exp); longdouble in float64 (the reference).
        return np.dtype(np.float32) if input_dtype.itemsize <= 4 else np.dtype(np.float64)
    return np.dtype(np.float64)


def real_image(name, a, ndim=2, *, allow_bool=True) -> np.ndarray:
    """``np.asarray(a)``, checked: a real numeric array (bool only with ``allow_bool``) of ``ndim``
    dimensions, none of them empty. The message names ``name`` and the shape or dtype it got."""
    a = np.asarray(a)
    if a.dtype.kind == "c":
        raise ValueError(f"{name} must be real, got dtype {a.dtype}")
    if a.dtype.kind not in ("biuf" if allow_bool else "iuf"):
        what = "a real numeric array" if allow_bool or a.dtype.kind != "b" else "a real-valued (not boolean) array"
        raise ValueError(f"{name} must be {what}, got dtype {a.dtype}")
    if a.ndim != ndim:
        shape = {2: "2-D (H, W)", 3: "3-D (H, W, C)"}.get(ndim, f"{ndim}-D")
        raise ValueError(f"{name} must be a {shape} array, got shape {a.shape}")
    if a.size == 0:
        raise ValueError(f"{name} must not be empty, got shape {a.shape}")
    return a
