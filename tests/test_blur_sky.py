"""The blur skips the background (sky) and gives the bits of the full computation.

With ``hbao_ref._blur_kernel.SKIP_BACKGROUND`` on (the default) every pass of the blur and of the
upsampling computes only the rectangles of its blocks of rows that hold foreground, and a band of
the separable blur without foreground is not computed at all. The plain computation over every
pixel (the switch off) is the twin: on scenes with a lot of sky, with every blur option (depth
only, the geometry terms, half-resolution upsampling, background given by ``background_depth``),
both give the same bytes. A test also counts the work, so that a skip that computes everything
would fail, and one compares a sky scene with the per-pixel loop of ``tests/reference/blur.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hbao_ref import BlurParams, Camera
from hbao_ref import _blur_full as F
from hbao_ref import _blur_kernel as K
from hbao_ref.blur import bilateral_upsample_blur, cross_bilateral_blur
from hbao_ref.synthetic import sphere_scene
from reference.blur import ref_blur

FAR = 1e4  # the "sky" depth of the background_depth scenes (background_depth=100 makes it background)


def _sky_scene(kind, shape=(46, 38), seed=0):
    """``(ao, depth, normals, camera, background_depth)`` with about 70 % background."""
    h, w = shape
    g = np.random.default_rng(seed)
    cam = Camera.perspective(60.0, w, h)
    z = 2.0 + g.random((h, w)) + (np.arange(w) > w // 2) * 1.5  # a depth edge
    sky = np.zeros((h, w), bool)
    sky[: int(0.65 * h)] = True  # the top rows are sky ...
    yy, xx = np.mgrid[:h, :w]
    sky &= (yy - 0.3 * h) ** 2 + (xx - 0.6 * w) ** 2 > (0.18 * h) ** 2  # ... but a ball sticks up into it
    if kind == "columns":  # sky on the left, a run of foreground at the right of the sky rows
        sky = xx < 0.7 * w
        sky[h - 5:, :] = False
    sky |= g.random((h, w)) < 0.05  # holes in the foreground
    bd = math.inf
    if kind == "background_depth":
        z[sky] = FAR
        bd = 100.0
    else:
        z[sky] = np.inf
    n = g.normal(size=(h, w, 3))
    n[..., 2] = np.abs(n[..., 2]) + 1.0
    ao = g.random((h, w))
    ao[sky & (g.random((h, w)) < 0.5)] = np.nan  # AO at background is never read
    return ao, z, n, cam, bd


def _plain(monkeypatch, fn):
    monkeypatch.setattr(K, "SKIP_BACKGROUND", False)
    try:
        return fn()
    finally:
        monkeypatch.setattr(K, "SKIP_BACKGROUND", True)


BLURS = {
    "seed15": dict(radius_px=7),
    "3x3": dict(),
    "r0": dict(radius_px=0),
    "skip-border": dict(radius_px=3, border="skip"),
    "absolute": dict(radius_px=4, range_mode="absolute", sigma_range=0.3),
    "gaussian": dict(radius_px=2, sigma_range=math.inf),
    "exact": dict(radius_px=2, separable=False),
    "wide": dict(radius_px=60),
    "normal": dict(radius_px=3, normal_power=8.0),
    "plane": dict(radius_px=3, range_reference="plane"),
    "both-exact": dict(radius_px=2, normal_power=2.5, range_reference="plane", separable=False),
    "nearest-depth": dict(radius_px=3, upsample="nearest_depth"),
    "nearest-depth-geo": dict(radius_px=2, upsample="nearest_depth", normal_power=4.0, range_reference="plane"),
}


@pytest.mark.parametrize("kind", ["ball", "columns", "background_depth"])
@pytest.mark.parametrize("blur", list(BLURS), ids=list(BLURS))
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_skipping_the_sky_gives_the_bits_of_the_full_computation(monkeypatch, kind, blur, dtype):
    ao, z, n, cam, bd = _sky_scene(kind)
    p = BlurParams(**BLURS[blur])
    monkeypatch.setattr(K, "_BLOCK", 3 * z.shape[1])  # blocks of 3 rows: some all sky, some cut to a run
    monkeypatch.setattr(F, "BAND", 7 * z.shape[1])  # bands of 7 rows, some all sky
    zh, aoh, nh = z[::2, ::2].copy(), ao[::2, ::2].copy(), n[::2, ::2].copy()

    def full():
        return cross_bilateral_blur(ao.astype(dtype), z, p, normals=n, camera=cam, background_depth=bd)

    def half():
        return bilateral_upsample_blur(aoh.astype(dtype), zh, z, p, normals_full=n, normals_half=nh, camera=cam,
                                       background_depth=bd)

    for fn in (full, half):
        got, want = fn(), _plain(monkeypatch, fn)
        assert got.dtype == dtype and got.tobytes() == want.tobytes(), fn.__name__
        fg = np.isfinite(z) & (z < bd)
        assert np.all(got[~fg] == 1) and np.mean(np.abs(got[fg] - np.nan_to_num(ao[fg]))) > 1e-3 or p.radius_px == 0


def test_the_sky_is_skipped_on_the_sphere_scene(monkeypatch):
    """The work done (elements of every block of every pass) on a 70 %-sky frame is about the
    foreground's share of the full computation's, for the blur and the upsampling."""
    d, cam, n = sphere_scene(160, 120, sky_fraction=0.7)
    fg = np.isfinite(d)
    assert 0.6 < 1 - fg.mean() < 0.85
    ao = np.random.default_rng(1).random(d.shape)
    dh, aoh = d[::2, ::2].copy(), ao[::2, ::2].copy()
    area = []
    real = K._Block.__init__

    def counting(self, r0, r1, num, den, zc, rng, work, spares, c0=0, c1=None):
        real(self, r0, r1, num, den, zc, rng, work, spares, c0, c1)
        area.append(self.w.size)

    monkeypatch.setattr(K._Block, "__init__", counting)
    for fn in (lambda: cross_bilateral_blur(ao, d, BlurParams(radius_px=7)),
               lambda: bilateral_upsample_blur(aoh, dh, d, BlurParams(radius_px=7)),
               lambda: cross_bilateral_blur(ao, d, BlurParams(radius_px=2, normal_power=8.0), normals=n)):
        area.clear()
        got = fn()
        skipped = sum(area)
        area.clear()
        want = _plain(monkeypatch, fn)
        assert got.tobytes() == want.tobytes()
        assert skipped <= (fg.mean() + 0.05) * sum(area), (skipped, sum(area))


def test_a_sky_scene_matches_the_per_pixel_loop():
    ao, z, n, cam, bd = _sky_scene("ball", shape=(17, 14), seed=3)
    for kw in (dict(r=3), dict(r=2, separable=False), dict(r=2, normals=n, camera=cam, normal_power=3.0,
                                                             reference="plane")):
        want = ref_blur(np.nan_to_num(ao), z, bd=bd, **kw)
        p = BlurParams(radius_px=kw["r"], separable=kw.get("separable", True), normal_power=kw.get("normal_power", 0.0),
                       range_reference=kw.get("reference", "depth"))
        got = cross_bilateral_blur(ao, z, p, normals=n, camera=cam, background_depth=bd)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_an_all_sky_frame_and_a_single_pixel():
    z = np.full((9, 11), np.inf)
    ao = np.full(z.shape, np.nan)
    assert np.all(cross_bilateral_blur(ao, z, BlurParams(radius_px=3)) == 1)
    z[4, 7] = 2.0
    ao[4, 7] = 0.25
    for p in (BlurParams(radius_px=3), BlurParams(radius_px=3, separable=False), BlurParams(radius_px=20)):
        out = cross_bilateral_blur(ao, z, p)
        assert out[4, 7] == 0.25 and np.all(np.delete(out.ravel(), 4 * 11 + 7) == 1)
