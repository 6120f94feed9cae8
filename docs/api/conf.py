"""Sphinx configuration of the API reference: ``python -m sphinx -E -W --keep-going -n docs/api OUT``.

``.ci/run`` builds it with warnings as errors. Cross-references are checked (``nitpicky``): a
reference resolves to the documented object it names (also when a docstring names it by another
path, e.g. ``hbao_ref.hbao`` for ``hbao_ref.estimator.hbao``, or by its short name from the docstring
of a function re-exported elsewhere: :func:`_missing_reference` follows the Python object); a reference to a name that exists in the code but has no page here (a private
helper) is shown as plain text; a reference to a name that does not exist fails the build.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "src"))

import hbao_ref  # noqa: E402

project = "hbao-ref"
release = version = hbao_ref.__version__
extensions = ["sphinx.ext.autodoc", "numpydoc"]
nitpicky = True
numpydoc_show_class_members = False
numpydoc_xref_param_type = False
numpydoc_validation_checks: set[str] = set()
autodoc_default_options = {"members": True}
autodoc_member_order = "bysource"
autodoc_typehints = "none"
html_theme = "alabaster"
html_static_path: list[str] = []
exclude_patterns = ["_build"]


def _lookup(path: str):
    """The Python object named by the dotted ``path`` (a module, then attributes), or ``_MISSING``."""
    parts = path.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        except Exception:  # noqa: BLE001  (a module that fails to import is not a target)
            return _MISSING
        for k, p in enumerate(parts[i:]):
            try:
                obj = getattr(obj, p)
            except AttributeError:
                # a dataclass field without a default, or an annotated attribute: it exists, as text
                known = set(getattr(obj, "__dataclass_fields__", ())) | set(getattr(obj, "__annotations__", ()))
                return _FIELD if p in known and k == len(parts) - i - 1 else _MISSING
        return obj
    return _MISSING


_MISSING, _FIELD = object(), object()


def _candidates(target: str, modname: str | None, clsname: str | None):
    """Where a reference may point: in the class, the module, its package, then ``hbao_ref``, then as written."""
    target = target.lstrip(".~")
    scopes = []
    if modname:
        if clsname:
            scopes.append(f"{modname}.{clsname}")
        scopes.append(modname)
        if "." in modname:
            scopes.append(modname.rsplit(".", 1)[0])
    scopes.append("hbao_ref")
    return [f"{s}.{target}" for s in scopes] + [target]


def _missing_reference(app, env, node, contnode):
    if node.get("refdomain") != "py":
        return None
    domain = env.get_domain("py")
    found = _MISSING
    for cand in _candidates(node["reftarget"], node.get("py:module"), node.get("py:class")):
        found = _lookup(cand)
        if found is not _MISSING:
            break
    if found is _MISSING:
        found = _anywhere(node["reftarget"].lstrip(".~"))
    if found is _MISSING:
        return None  # a name that does not exist: the warning stands, and -W fails the build
    documented = _documented(env)
    name = documented.get(id(found))
    if name is not None:
        ref = domain.resolve_xref(env, node["refdoc"], app.builder, node["reftype"] if node["reftype"] != "obj"
                                  else "obj", name, node, contnode)
        if ref is None:
            ref = domain.resolve_any_xref(env, node["refdoc"], app.builder, name, node, contnode)
            ref = ref[0][1] if ref else None
        if ref is not None:
            return ref
    return contnode  # it exists, with no page of its own: plain text


def _anywhere(target: str):
    """``target`` looked up in every loaded module of the package (a docstring of a re-exported function
    names its own module's constants): the object if the modules that have it agree on one, else ``_MISSING``."""
    found = {}
    for name in [m for m in list(sys.modules) if m == "hbao_ref" or m.startswith("hbao_ref.")]:
        obj = _lookup(f"{name}.{target}")
        if obj is not _MISSING and obj is not _FIELD:
            found[id(obj)] = obj
    return next(iter(found.values())) if len(found) == 1 else _MISSING


def _documented(env):
    cache = getattr(env, "_hbao_documented", None)
    if cache is None:
        cache = {}
        for name in env.get_domain("py").objects:
            obj = _lookup(name)
            if obj is not _MISSING and obj is not _FIELD and not isinstance(obj, (int, float, str, bytes, bool, type(None))):
                cache.setdefault(id(obj), name)
        env._hbao_documented = cache
    return cache


def setup(app):
    app.connect("missing-reference", _missing_reference)
