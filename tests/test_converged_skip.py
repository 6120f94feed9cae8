"""The converged march with skipping (hbao_ref.converged_march) against the plain march (its slow twin).

Skipping leaves out only samples that provably cannot raise the horizon, so the two must agree bit
for bit: on every bundled scene, for the settings the bound covers, whole images and ``pixels=``
subsets, float64 and float32. The bounds themselves are checked against directly computed
sample geometry, and a check that the skipping really skips (else the test of equality is empty).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hbao_ref import Camera, HBAOParams, converged_hbao
from hbao_ref import converged as cv
from hbao_ref import converged_march as cm
from hbao_ref.scenes import SCENES, load_scene


def _both(depth, cam, p, **kw):
    old = cv.SKIP
    try:
        cv.SKIP = True
        fast = converged_hbao(depth, cam, p, **kw)
        cv.SKIP = False
        slow = converged_hbao(depth, cam, p, **kw)
    finally:
        cv.SKIP = old
    return fast, slow


def _crop(name, h=96, w=128):
    """A crop of a bundled scene (a camera with the same intrinsics, shifted centre)."""
    d, cam, nrm = load_scene(name)
    H, W = cam.shape
    r0, c0 = (H - h) // 2, (W - w) // 2
    c = Camera.from_intrinsics(cam.fx, cam.fy, cam.cx - c0, cam.cy - r0, w, h) if not cam.ortho else \
        Camera.orthographic(h / cam.fy, w, h)
    return d[r0:r0 + h, c0:c0 + w], c, nrm[r0:r0 + h, c0:c0 + w]


@pytest.mark.parametrize("name", SCENES)
def test_bundled_scenes_bit_identical(name):
    d, cam, nrm = load_scene(name)
    p = HBAOParams(radius=0.5 if name == "synthetic" else 0.1, angle_bias_deg=30.0)
    H, W = cam.shape
    rng = np.random.default_rng(7)
    pix = np.stack([rng.integers(0, H, 3000), rng.integers(0, W, 3000)], axis=1)
    fast, slow = _both(d, cam, p, directions=12, normals=nrm, pixels=pix, workers=1)
    assert np.array_equal(fast, slow)
    assert np.any(slow < 1 - 1e-3)  # something is occluded: the comparison is not empty


SETTINGS = [
    dict(angle_bias_deg=30.0),
    dict(angle_bias_deg=0.0),
    dict(angle_bias_deg=10.0, falloff="none"),
    dict(angle_bias_deg=30.0, offscreen="skip"),
    dict(angle_bias_deg=30.0, tangent="direction"),
    dict(angle_bias_deg=30.0, tangent="direction", angle_bias_mode="tangent"),
    dict(angle_bias_deg=30.0, sky_depth=3.0),
    dict(angle_bias_deg=20.0, contrast=1.5),
]


@pytest.mark.parametrize("kw", SETTINGS, ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()))
@pytest.mark.parametrize("name", ["bunny", "blender"])
def test_settings_bit_identical(name, kw):
    d, cam, nrm = _crop(name)
    p = HBAOParams(radius=0.15, **kw)
    fast, slow = _both(d, cam, p, directions=8, normals=nrm, workers=1)
    assert np.array_equal(fast, slow)


@pytest.mark.parametrize("limit", [0.0, 1.0])
@pytest.mark.parametrize("bias", [0.0, 30.0])
def test_need_limit_either_way(limit, bias):
    # NEED_LIMIT 0: every tile marches plainly after two directions; 1: never (every block judged,
    # at bias 0 nearly all of them passing: the candidates' rounds at their largest).
    d, cam, nrm = _crop("bunny", 48, 64)
    p = HBAOParams(radius=0.15, angle_bias_deg=bias)
    old = cm.NEED_LIMIT
    try:
        cm.NEED_LIMIT = limit
        fast, slow = _both(d, cam, p, directions=6, normals=nrm, workers=1)
    finally:
        cm.NEED_LIMIT = old
    assert np.array_equal(fast, slow)


def test_float32_and_reconstructed_normals():
    d, cam, _ = _crop("dragon")
    p = HBAOParams(radius=0.15, angle_bias_deg=30.0)
    fast, slow = _both(d, cam, p, directions=8, dtype=np.float32, workers=1)
    assert fast.dtype == np.float32 and np.array_equal(fast, slow)


def test_orthographic_scene():
    # A bumpy height field under an orthographic camera (the ortho branch of the bound).
    h, w = 80, 96
    y, x = np.mgrid[0:h, 0:w]
    depth = 5.0 - 0.4 * np.sin(x / 6.0) * np.cos(y / 9.0) - 0.3 * ((x - 48) ** 2 + (y - 40) ** 2 < 200)
    cam = Camera.orthographic(4.0, w, h)
    p = HBAOParams(radius=0.4, angle_bias_deg=15.0)
    fast, slow = _both(depth, cam, p, directions=8, workers=1)
    assert np.array_equal(fast, slow)
    assert np.any(slow < 0.99)


def test_band_of_rows_and_processes():
    # A band of full rows (what batch.converged_bands computes), in worker processes.
    from hbao_ref import parallel

    d, cam, nrm = load_scene("bunny")
    H, W = cam.shape
    pix = np.stack(np.mgrid[100:108, 0:W], -1).reshape(-1, 2)
    p = HBAOParams(radius=0.1, angle_bias_deg=30.0)
    old = parallel.PROCESSES
    try:
        parallel.PROCESSES = "processes"
        fast, _ = _both(d, cam, p, directions=8, normals=nrm, pixels=pix, workers=2)
    finally:
        parallel.PROCESSES = old
    _, slow = _both(d, cam, p, directions=8, normals=nrm, pixels=pix, workers=1)
    assert np.array_equal(fast, slow)


def test_skipping_skips():
    # Most samples of a bundled scene are left out (else the equality tests above test nothing new).
    d, cam, nrm = _crop("bunny")
    p = HBAOParams(radius=0.15, angle_bias_deg=30.0)
    stats = [0, 0, 0]
    real = cm.march_tile

    def counting(*args):
        return real(*args, stats=stats)

    old = cv.SKIP
    try:
        cv.SKIP = True
        cm_march = cm.march_tile
        cm.march_tile = counting
        converged_hbao(d, cam, p, directions=8, normals=nrm, workers=1)
    finally:
        cm.march_tile = cm_march
        cv.SKIP = old
    judged, _, evaluated = stats
    assert judged > 0 and evaluated < 0.2 * judged


def test_unsupported_settings_run_plainly():
    p = HBAOParams(radius=0.1, offscreen="edge_depth")
    assert not cm.supported(p, Camera.perspective(60, 8, 8))
    assert not cm.supported(HBAOParams(radius=0.1, angle_bias_mode="tangent"), Camera.perspective(60, 8, 8))
    assert cm.supported(HBAOParams(radius=0.1), Camera.orthographic(2.0, 8, 8))


@pytest.mark.parametrize("ortho", [False, True])
def test_block_test_holds_for_random_geometry(ortho):
    # Whenever a sample of a block counts (|D'| < 1) and has sin(phi) > T, computed from the unprojected
    # points themselves, the block test says the block may rise; and it rejects most blocks above their
    # largest sin(phi) (it is not vacuous).
    rng = np.random.default_rng(3 + ortho)
    cam = Camera.orthographic(3.0, 320, 240) if ortho else Camera.perspective(70, 320, 240)
    ax, bx, ay, by = cam.unproject_coefficients()
    R = 1.0
    ex, ey = (bx / R, by / R) if ortho else (ax, ay)

    class B:  # the bound's per-pixel constants, as converged_march._Bounds holds them
        pass

    held, rejected, tried = 0, 0, 0
    for _ in range(400):
        x, y = rng.uniform(0, 320), rng.uniform(0, 240)
        theta = rng.uniform(0, 2 * math.pi)
        m0 = int(rng.integers(2, 40))
        L = int(rng.integers(1, 9))
        c, s = math.cos(theta), -math.sin(theta)
        unit = 1 / max(abs(c), abs(s))
        ms = np.arange(m0, m0 + L)
        ocol = np.floor(ms * unit * c + 0.5)
        orow = np.floor(ms * unit * s + 0.5)
        dp = rng.uniform(2, 40) if not ortho else rng.uniform(-5, 5)
        g = dp - rng.uniform(-1.5, 1.5, size=L) * rng.uniform(0, 1)
        if not ortho:
            g = np.maximum(g, 0.05)
        col, row = math.floor(x), math.floor(y)
        kx, ky = (col + 0.5 - cam.cx) * ax, (row + 0.5 - cam.cy) * ay
        if ortho:
            P = np.array([(col + 0.5 - cam.cx) * bx, -(row + 0.5 - cam.cy) * by, -dp]) / R
            S = np.stack([(col + ocol + 0.5 - cam.cx) * bx, -(row + orow + 0.5 - cam.cy) * by, -g * R], 1) / R
        else:
            P = dp * np.array([kx, -ky, -1.0])
            S = g[:, None] * np.stack([kx + ax * ocol, -(ky + ay * orow), -np.ones(L)], axis=1)
        D = S - P
        r = np.linalg.norm(D, axis=1)
        valid = r < 1
        if not valid.any():
            continue
        sin_phi = (D[:, 2] / r)[valid].max()
        w = np.stack([ex * ocol, -ey * orow], 1)
        wmin = float(np.linalg.norm(w, axis=1).min())
        qpar = None
        if not ortho:
            b = B()
            b.kx, b.ky, b.ex, b.ey = np.array([kx]), np.array([ky]), ex, ey
            qpar = cm._qpar(b, np.array([math.hypot(kx, ky)]), ocol, orow)
            # the bound of q_P . w / |w| holds for every offset
            q_dot = (w @ np.array([kx, -ky])) / np.linalg.norm(w, axis=1)
            assert qpar[0] >= q_dot.max() - 1e-15
        dz = np.array([dp - g.min()])
        for T in (sin_phi - 1e-12, rng.uniform(-1, 1)):
            need = cm._BlockTest(np.array([T]), np.array([dp]), qpar, ortho).need(dz, wmin)[0]
            tried += T > sin_phi
            if T < sin_phi:
                assert need, (T, sin_phi)
                held += 1
            elif not need:
                rejected += 1
    assert held > 100
    assert rejected > 0.3 * tried


@pytest.mark.parametrize("radius", [1e-101, 1e99, 1e101])
def test_extreme_scales_bit_identical(radius):
    # d' = d / R beyond the block test's TAME scales (1e101: every d' below 1e-100) marches plainly;
    # just inside them (1e99) the skipping runs on d' near 1e-99. Either way the plain march's bits.
    d, cam, nrm = _crop("bunny", 32, 48)
    p = HBAOParams(radius=radius, angle_bias_deg=30.0, max_radius_px=12.0)
    fast, slow = _both(d, cam, p, directions=8, normals=nrm, workers=1)
    assert np.array_equal(fast, slow)


def test_arc_floor_holds_for_random_normals():
    # arc_floor(lo, hi) never exceeds sin(t + bias) of the slice of any offset angle in [lo, hi], computed
    # from the slice tangent T = (n.V) D - (n.D) V of an offset D at that angle (1 where t + bias >= 90 deg,
    # where a sample does not count); and it is close to that minimum (within the room the arc leaves).
    from hbao_ref.march import TileConstants
    from hbao_ref.prepare import prepare_params

    rng = np.random.default_rng(5)
    h, w = 24, 32
    cam = Camera.perspective(75, w, h)
    depth = rng.uniform(2, 6, (h, w))
    nrm = rng.normal(size=(h, w, 3))
    nrm[..., 2] = np.abs(nrm[..., 2]) + 0.2  # facing the camera (+z towards the eye)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    p = HBAOParams(radius=0.5, angle_bias_deg=30.0, steps=1, directions=8, noise="none")
    prep = prepare_params(depth, cam, p, nrm, np.float64)
    idx = np.arange(h * w)
    tc = TileConstants(prep, idx, np.float64, p)
    bd = cm._Bounds(prep, tc, p)
    ax, _, ay, _ = cam.unproject_coefficients()
    n = np.stack([tc.nx, tc.ny, tc.nz], 1)
    V = np.stack([tc.vx, tc.vy, tc.vz], 1)
    q = np.stack([tc.kx, -tc.ky, -np.ones(idx.size)], 1)
    b = math.radians(30.0)
    held = gap = 0
    for _ in range(60):
        lo = rng.uniform(-math.pi, math.pi)
        hi = lo + rng.uniform(0, 0.6)
        f = bd.arc_floor(lo, hi)
        truth = np.full(idx.size, np.inf)
        for psi in np.linspace(lo, hi, 41):
            # the texel at a small offset along psi (x right, y up), on its own ray at the pixel's depth
            D = np.stack([ax * math.cos(psi) * np.ones(idx.size), ay * math.sin(psi) * np.ones(idx.size),
                          np.zeros(idx.size)], 1)
            D = D + 1e-6 * q  # any depth change lies in the same slice (it holds the eye and P)
            T = (n * V).sum(1)[:, None] * D - (n * D).sum(1)[:, None] * V
            t = np.arcsin(np.clip(T[:, 2] / np.linalg.norm(T, axis=1), -1, 1))
            truth = np.minimum(truth, np.where(t + b >= math.pi / 2, 1.0, np.sin(t + b)))
        ok = np.isfinite(f)
        assert np.all(f[ok] <= truth[ok] + 1e-9)
        held += int(ok.sum())
        gap = max(gap, float(np.max(truth[ok] - f[ok], initial=0)))
    assert held > 0.5 * 60 * idx.size  # most pixels get a floor
    assert gap < 0.2  # tight: apart only where an end passes t + bias = 90 deg (there the truth is 1)
