"""Checks once, at the entry: a public call copies the caller's depth image once (docs/architecture.md).

In the manner of scikit-image's ``denoise_bilateral`` and ``_denoise_bilateral``: ``hbao``,
``converged_hbao`` and ``render`` validate and convert their input once, then call functions that
trust it (``hbao_unchecked``, ``prepare_unchecked``, ``reconstruct_normals_unchecked``,
``downsample_depth_unchecked``). A copy is counted wherever NumPy's array constructors return a new
array, not sharing memory with its argument, that holds the depth image's values exactly (float64,
the same shape): the copy that ``check_depth`` makes, or any other.
"""

from __future__ import annotations

import numpy as np
import pytest

from hbao_ref import BlurParams, HBAOParams, converged_hbao, hbao, render
from hbao_ref.synthetic import sphere_scene

#: NumPy's functions that can copy an array (``np.copy`` included).
COPIERS = ("array", "asarray", "ascontiguousarray", "asanyarray", "asfortranarray", "require", "copy")


@pytest.fixture
def scene():
    d, cam, n = sphere_scene(48, 32, sky_fraction=0.3)
    return np.ascontiguousarray(d, dtype=np.float64), cam, n


@pytest.fixture
def count_copies(monkeypatch):
    """``count(depth, fn)``: how many copies of ``depth`` NumPy's constructors make while ``fn()`` runs."""

    def count(depth, fn):
        copies = []
        for name in COPIERS:
            real = getattr(np, name)

            def wrapped(*args, _real=real, **kwargs):
                out = _real(*args, **kwargs)
                src = args[0] if args else None
                if (isinstance(src, np.ndarray) and isinstance(out, np.ndarray) and out.shape == depth.shape
                        and out.dtype == np.float64 and not np.shares_memory(out, src)
                        and not np.shares_memory(out, depth) and np.array_equal(out, depth, equal_nan=True)):
                    copies.append(_real)
                return out

            monkeypatch.setattr(np, name, wrapped)
        try:
            fn()
        finally:
            monkeypatch.undo()
        return len(copies)

    return count


def test_the_counter_sees_a_copy(scene, count_copies):
    d, _, _ = scene
    assert count_copies(d, lambda: np.array(d, dtype=np.float64, copy=True)) == 1
    assert count_copies(d, lambda: (np.array(d, copy=True), np.ascontiguousarray(np.asarray(d) + 0.0))) == 1
    assert count_copies(d, lambda: np.asarray(d)) == 0  # no copy: the same memory


P = HBAOParams(radius=0.5)


@pytest.mark.parametrize("call", [
    "hbao", "converged_hbao", "render full", "render full, normals blur", "render half",
    "render half, normals blur, given normals", "hbao, ndotv", "render half, ndotv",
])
def test_a_public_call_copies_the_depth_once(scene, count_copies, call):
    d, cam, n = scene
    calls = {
        "hbao": lambda: hbao(d, cam, P, workers=1),
        "converged_hbao": lambda: converged_hbao(d, cam, P, directions=4, workers=1),
        "render full": lambda: render(d, cam, P, workers=1),
        "render full, normals blur": lambda: render(d, cam, P, blur=BlurParams(normal_power=2.0), workers=1),
        "render half": lambda: render(d, cam, P, resolution="half", workers=1),
        "render half, normals blur, given normals": lambda: render(
            d, cam, P, normals=n, blur=BlurParams(normal_power=2.0, range_reference="plane"), resolution="half",
            workers=1),
        "hbao, ndotv": lambda: hbao(d, cam, HBAOParams.preset("hbao_plus", radius=0.5), workers=1),
        "render half, ndotv": lambda: render(d, cam, HBAOParams.preset("hbao_plus", radius=0.5), resolution="half",
                                             workers=1),
    }
    assert count_copies(d, calls[call]) == 1


def test_the_input_is_never_modified(scene):
    d, cam, n = scene
    keep = d.copy()
    render(d, cam, P, normals=n, blur=BlurParams(normal_power=2.0), resolution="half", workers=1)
    hbao(d, cam, P, workers=1)
    assert np.array_equal(d, keep, equal_nan=True)
