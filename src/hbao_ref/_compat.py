"""Deprecation shims kept for one release (0.2), so that callers of the 0.1 API keep working, warned.

Each shim says what replaces it. Remove this module, and every use of it, in 0.3.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import warnings

__all__ = ["keyword_only_options", "moved_to_cli", "MOVED_TO_CLI"]

#: Functions of the command line that lived in library modules in 0.1: module -> names, now in
#: ``hbao_ref.cli`` (the top layer, which no library module imports).
MOVED_TO_CLI = {
    "hbao_ref.comparison": ("add_compare_arguments", "run_compare"),
    "hbao_ref.batch": ("add_batch_arguments", "cmd_batch"),
}


def moved_to_cli(module: str, name: str):
    """A module ``__getattr__``'s answer for ``name``: the function of :data:`MOVED_TO_CLI` from
    ``hbao_ref.cli``, with a ``DeprecationWarning`` naming its new home; else ``AttributeError``."""
    if name not in MOVED_TO_CLI.get(module, ()):
        raise AttributeError(f"module {module!r} has no attribute {name!r}")
    warnings.warn(f"{module}.{name} is deprecated; use hbao_ref.cli.{name} (the command line)",
                  DeprecationWarning, stacklevel=3)
    return getattr(importlib.import_module("hbao_ref.cli"), name)


def keyword_only_options(fn):
    """Accept, with a ``DeprecationWarning``, the 0.1 positional form of options that are now keyword-only.

    ``fn``'s signature is the new one (options after ``*``); ``inspect.signature`` of the wrapper
    shows it (the wrapper sets ``__wrapped__``), so ``tests/test_api.py`` sees the new shape. A call
    with more positional arguments than ``fn`` takes is mapped onto its keyword-only parameters, in
    their order, and warns.
    """
    sig = inspect.signature(fn)
    params = list(sig.parameters.values())
    positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    keyword_only = [p.name for p in params if p.kind is p.KEYWORD_ONLY]

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if len(args) > len(positional):
            extra = args[len(positional):]
            if len(extra) > len(keyword_only):
                raise TypeError(f"{fn.__name__}() takes {len(positional)} positional arguments, got {len(args)}")
            names = keyword_only[: len(extra)]
            twice = sorted(set(names) & set(kwargs))
            if twice:
                raise TypeError(f"{fn.__name__}() got multiple values for {', '.join(twice)}")
            warnings.warn(f"{fn.__name__}(): passing {', '.join(names)} by position is deprecated; pass "
                          + ", ".join(f"{n}=..." for n in names), DeprecationWarning, stacklevel=2)
            kwargs.update(zip(names, extra))
            args = args[: len(positional)]
        return fn(*args, **kwargs)

    return wrapper
