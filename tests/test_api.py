"""The shape of the public API (issue 17), in the manner of dm_pix's ``api_test.py``.

Every public module (a module of the package whose name does not start with ``_``) lists its public
names in ``__all__``; every option (a parameter with a default) of every public function,
method and class is keyword-only, except ``params``, the settings object that leads every
function that has settings. The leading data arguments (no default) stay positional.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

import hbao_ref

#: The command line is not a Python API: ``main(argv=None)`` is argparse's convention.
NOT_API = {"hbao_ref.cli", "hbao_ref.__main__"}
#: A parameter with a default that may stay positional.
POSITIONAL_OPTIONS = {"params"}


def _public_modules():
    names = ["hbao_ref"]
    for info in pkgutil.walk_packages(hbao_ref.__path__, "hbao_ref."):
        if any(part.startswith("_") for part in info.name.split(".")[1:]) or info.name in NOT_API:
            continue
        names.append(info.name)
    return names


MODULES = _public_modules()


def _own_public_names(mod):
    """Functions and classes defined in ``mod`` itself (not imported) whose names are public."""
    for name, obj in vars(mod).items():
        if name.startswith("_") or not (inspect.isfunction(obj) or inspect.isclass(obj)):
            continue
        if getattr(obj, "__module__", None) == mod.__name__:
            yield name


def _callables(mod):
    """(qualified name, callable) for every function, class and public method named in ``mod.__all__``."""
    for name in getattr(mod, "__all__", []):
        obj = getattr(mod, name)
        if inspect.isfunction(obj):
            yield f"{mod.__name__}.{name}", obj
        elif inspect.isclass(obj) and obj.__module__.startswith("hbao_ref"):
            yield f"{mod.__name__}.{name}", obj
            for attr, member in vars(obj).items():
                if attr.startswith("_"):
                    continue
                if isinstance(member, (classmethod, staticmethod)):
                    member = member.__func__
                if inspect.isfunction(member):
                    yield f"{mod.__name__}.{name}.{attr}", member


def test_the_package_has_public_modules():
    # The enumeration itself must find the package's modules, or every test below passes vacuously.
    for expected in ("hbao_ref.estimator", "hbao_ref.blur", "hbao_ref.params", "hbao_ref.noise"):
        assert expected in MODULES


@pytest.mark.parametrize("modname", MODULES)
def test_every_public_name_is_in_all(modname):
    mod = importlib.import_module(modname)
    assert hasattr(mod, "__all__"), f"{modname} has no __all__"
    missing = sorted(set(_own_public_names(mod)) - set(mod.__all__))
    assert not missing, f"{modname}: public names missing from __all__: {missing}"
    absent = sorted(n for n in mod.__all__ if not hasattr(mod, n))
    assert not absent, f"{modname}.__all__ names what the module does not have: {absent}"


def test_the_package_reexports_the_pipeline():
    # Every public function and class of the stage modules that a notebook calls is one import away.
    for name in ("hbao", "converged_hbao", "render", "cross_bilateral_blur", "bilateral_upsample_blur",
                 "apply_ao", "noise_texture", "reconstruct_normals", "HBAOParams", "BlurParams", "Camera"):
        assert name in hbao_ref.__all__, name


@pytest.mark.parametrize("modname", MODULES)
def test_options_are_keyword_only(modname):
    mod = importlib.import_module(modname)
    bad = []
    for qual, fn in _callables(mod):
        try:
            sig = inspect.signature(fn)
        except (TypeError, ValueError):  # pragma: no cover - builtins without a signature
            continue
        for p in sig.parameters.values():
            if p.default is not p.empty and p.kind is p.POSITIONAL_OR_KEYWORD and p.name not in POSITIONAL_OPTIONS:
                bad.append(f"{qual}({p.name}=...)")
    assert not bad, f"options that can be passed by position (make them keyword-only): {bad}"


def test_the_checks_can_fail():
    """The rule above catches a positional option and a name missing from __all__."""
    import types

    mod = types.ModuleType("hbao_ref.fake")
    src = "def f(a, b=1):\n    pass\n__all__ = []\n"
    exec(compile(src, "fake", "exec"), mod.__dict__)
    mod.f.__module__ = "hbao_ref.fake"
    assert list(_own_public_names(mod)) == ["f"]
    mod.__all__ = ["f"]
    sig = inspect.signature(dict(_callables(mod))["hbao_ref.fake.f"])
    assert sig.parameters["b"].kind is inspect.Parameter.POSITIONAL_OR_KEYWORD
