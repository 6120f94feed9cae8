"""The examples (``>>>``) in the public docstrings run, and give what they say (issue 17).

Every public module of the package is searched (``tests/test_api.py`` says which modules are
public); a failing example fails here with doctest's report. Examples are documentation, not
truths: the truths are the other tests.
"""

from __future__ import annotations

import doctest
import importlib

import pytest

from test_api import MODULES

import hbao_ref

OPTIONS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


@pytest.mark.parametrize("modname", MODULES)
def test_examples_run(modname):
    mod = importlib.import_module(modname)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=OPTIONS)
    tests = [t for t in finder.find(mod, modname) if t.examples]
    failures = []
    for t in tests:
        runner.run(t, out=failures.append)
    assert runner.failures == 0, "".join(failures)


def test_every_public_function_of_the_package_has_an_example():
    missing = []
    for name in hbao_ref.__all__:
        obj = getattr(hbao_ref, name)
        if not callable(obj):
            continue
        if ">>>" not in (obj.__doc__ or ""):
            missing.append(name)
    assert not missing, f"public names without an example (>>>) in their docstring: {missing}"
