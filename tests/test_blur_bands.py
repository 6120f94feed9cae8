"""The banded separable blur (issue 18) gives the bits of the whole-image passes it replaced.

``hbao_ref._blur_full.separable_bands`` runs X pass, normalisation, Y pass and finish band by band, each
band recomputing the X pass on its halo rows; the whole-image form is composed here from the
same module's passes (``pass_1d`` over the whole image, as the blur did before, and as its
geometry-term path still does). Bands of a few rows, bands that do not divide the height, and
the image's top and bottom edges (where the Y pass pads) must all give the same bits.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hbao_ref import BlurParams, cross_bilateral_blur
from hbao_ref import _blur_full as F
from hbao_ref import _blur_inputs as I
from hbao_ref import _blur_kernel as K


def _whole_image(ao, depth, p, work):
    z, valid = I.depth_image("depth", depth, np.dtype(work), math.inf)
    a = I.ao_image("ao", np.asarray(ao), valid, np.dtype(work))
    b = valid.astype(work)
    rng = None if math.isinf(p.sigma_range) else K.Range(z, valid, p.sigma_range, p.range_mode, np.dtype(work),
                                                          z.max())
    r, sigma = p.radius_px, p.effective_sigma_spatial
    num, den = K.pass_1d(a, b, z, rng, r, sigma, p.border, 1, work)
    t = np.zeros(z.shape, dtype=work)
    np.divide(num, den, out=t, where=valid)
    num, den = K.pass_1d(t, b, z, rng, r, sigma, p.border, 0, work)
    return K.finish(num, den, valid, work)


@pytest.mark.parametrize("params", [BlurParams(), BlurParams(radius_px=3, border="skip"),
                                    BlurParams(radius_px=4, range_mode="absolute", sigma_range=0.05),
                                    BlurParams(radius_px=2, sigma_range=np.inf)], ids=["seed", "skip", "abs", "plain"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("band_rows", [1, 5, 16, 1000])
def test_bands_equal_whole_image_passes(monkeypatch, params, dtype, band_rows):
    rng = np.random.default_rng(3)
    H, W = 37, 29
    depth = 2.0 + rng.random((H, W)) + (np.arange(W) > 14) * 1.5  # a depth edge
    depth[rng.random((H, W)) < 0.1] = np.inf  # background
    ao = rng.random((H, W))
    ref = _whole_image(ao, depth, params, dtype)
    assert np.mean(np.abs(ref - np.where(np.isfinite(depth), ao, 1))) > 0.05  # the blur changed something
    monkeypatch.setattr(F, "BAND", band_rows * W)
    got = cross_bilateral_blur(ao, depth, params, dtype=dtype)
    assert got.dtype == dtype and got.tobytes() == ref.tobytes()
