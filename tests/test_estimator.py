"""The estimator against its slow loop, closed forms, planes, scale and determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

import hbao_ref
from hbao_ref import Camera, HBAOParams, converged_hbao, hbao, noise_texture

from reference.estimator import hbao_loop, hbao_pixel, reconstructed_normal
from scenes import plane_depth, random_normals, random_scene, tilted_normal

# ----------------------------------------------------------------------------- slow loop equality

LOOP_CASES = [
    dict(),
    dict(angle_bias_deg=30.0),
    dict(falloff="none"),
    dict(offscreen="skip"),
    dict(angle_bias_deg=10.0, falloff="none", offscreen="skip", directions=3, steps=9),
    dict(max_radius_px=3.0, steps=8),
    dict(noise="none", directions=1, steps=1),
    dict(background_depth=40.0, noise_size=3, seed=7),
]


@pytest.mark.parametrize("case", range(len(LOOP_CASES)))
@pytest.mark.parametrize("ortho", [False, True])
@pytest.mark.parametrize("given_normals", [False, True])
def test_vectorised_equals_slow_loop(case, ortho, given_normals):
    rng = np.random.default_rng(1000 + case + 10 * ortho + 100 * given_normals)
    depth, cam = random_scene(rng, ortho=ortho)
    params = HBAOParams(radius=2.0 if not ortho else 3.0, **LOOP_CASES[case])
    normals = random_normals(rng, depth.shape) if given_normals else None
    noise = None if params.noise == "none" else noise_texture(size=params.noise_size, seed=params.seed)
    fast = hbao(depth, cam, params, normals=normals)
    slow = hbao_loop(depth, cam, params, normals=normals, noise=noise)
    assert fast.shape == depth.shape and fast.dtype == np.float64
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-10)
    # The scene must exercise the estimator: some occlusion, not everywhere.
    assert (slow < 1 - 1e-3).sum() >= (5 if params.directions * params.steps > 1 else 1)


def test_caller_noise_equals_slow_loop():
    rng = np.random.default_rng(5)
    depth, cam = random_scene(rng, H=9, W=10)
    noise = rng.uniform(0, 1, size=(3, 5, 2))
    params = HBAOParams(radius=2.0)
    np.testing.assert_allclose(hbao(depth, cam, params, noise=noise), hbao_loop(depth, cam, params, noise=noise),
                               rtol=0, atol=1e-10)


def test_pixels_subset_equals_full_image():
    rng = np.random.default_rng(6)
    depth, cam = random_scene(rng, H=12, W=14)
    params = HBAOParams(radius=2.0)
    full = hbao(depth, cam, params)
    pix = np.array([[0, 0], [5, 7], [11, 13], [3, 2], [5, 7]])
    np.testing.assert_array_equal(hbao(depth, cam, params, pixels=pix), full[pix[:, 0], pix[:, 1]])


def test_reconstructed_normals_equal_slow_loop():
    rng = np.random.default_rng(8)
    for ortho in (False, True):
        depth, cam = random_scene(rng, ortho=ortho)
        n = hbao_ref.estimator.prepare(depth, cam, radius=1.0).geometry_at(np.arange(depth.size))[2]
        n = np.stack(n, axis=-1).reshape(depth.shape + (3,))
        np.testing.assert_array_equal(  # the whole-image function computes the same
            np.nan_to_num(n, nan=7.0), np.nan_to_num(hbao_ref.reconstruct_normals(depth, cam), nan=7.0))
        for i in range(depth.shape[0]):
            for j in range(depth.shape[1]):
                d = depth[i, j]
                if not (math.isfinite(d) and d > 0):
                    assert np.all(np.isnan(n[i, j]))
                    continue
                np.testing.assert_allclose(n[i, j], reconstructed_normal(depth, cam, i, j), atol=1e-12)


# ----------------------------------------------------------------------------- closed forms

def cliff_A_infinite(H, d):
    """R -> infinity, W = 1: A = 1 - atan(H/d) / pi (derivation in docs/algorithm.md)."""
    return 1 - math.atan(H / d) / math.pi


def cliff_A_finite(H, d, R):
    """Finite R, W = 1: the slices whose cliff edge lies farther than R drop out.

    In slice theta the nearest plateau point is at horizontal distance d / cos(theta),
    height H; it counts while (d / cos theta)^2 + H^2 < R^2, i.e. |theta| < theta0 with
    cos(theta0) = d / sqrt(R^2 - H^2).  A = 1 - asin(H sin(theta0) / sqrt(d^2 + H^2)) / pi.
    """
    if R * R <= d * d + H * H:
        return 1.0
    s0 = math.sqrt(1 - d * d / (R * R - H * H))
    return 1 - math.asin(H * s0 / math.hypot(d, H)) / math.pi


def test_cliff_finite_form_tends_to_infinite_form():
    for H, d in [(20, 200), (100, 200), (200, 200), (300, 50)]:
        assert abs(cliff_A_finite(H, d, 1e7) - cliff_A_infinite(H, d)) < 1e-6
        assert cliff_A_finite(H, d, math.hypot(H, d) * 0.999) == 1.0


def cliff_scene(rows, cols, edge_col, H, ground=1000.0):
    """Orthographic height field, 1 px = 1 unit: flat ground, a plateau of height H from column edge_col."""
    cam = Camera.orthographic(rows, cols, rows)
    depth = np.full((rows, cols), ground)
    depth[:, edge_col:] = ground - H
    normals = np.zeros((rows, cols, 3))
    normals[..., 2] = 1.0
    return depth, cam, normals


def test_converged_cliff_infinite_radius():
    # P at horizontal distance d = 200 px from the cliff foot (the plateau's first texel centre
    # is at d + 0.5); H/d = 0.1. 2001 rows keep the cliff edge in view up to |theta| = 78.7 deg;
    # the slices beyond contribute at most (1/pi) (H/d) (1 - sin 78.7 deg) = 6e-4 (skipped off-screen).
    H, d = 20.0, 200
    depth, cam, normals = cliff_scene(2001, 300, 250, H)
    pix = np.array([[1000, 250 - d]])
    A = converged_hbao(depth, cam, HBAOParams(radius=1e5, angle_bias_deg=0.0, falloff="none", offscreen="skip",
                                              max_radius_px=1100), directions=64, normals=normals, pixels=pix)
    assert abs(A[0] - cliff_A_infinite(H, d)) < 2e-3
    assert A[0] < 0.975  # and it is not trivially 1


@pytest.mark.parametrize("H,R", [(100.0, 300.0), (200.0, 400.0)])
def test_converged_cliff_finite_radius(H, R):
    # Several distances d >= 200 px from the cliff at once; the plateau's first texel centre is at d + 0.5.
    edge = 450
    ds = np.array([200, 210, 230, 250])
    depth, cam, normals = cliff_scene(2 * int(R) + 21, edge + int(R) + 20, edge, H)
    pix = np.stack([np.full(ds.size, R + 10), edge - ds], axis=1).astype(int)
    A = converged_hbao(depth, cam, HBAOParams(radius=R, angle_bias_deg=0.0, falloff="none"), normals=normals,
                       pixels=pix)
    expected = np.array([cliff_A_finite(H, d + 0.5, R) for d in ds])
    assert np.max(np.abs(A - expected)) < 2e-3
    assert np.min(expected) < 0.95


def pit_scene(rho=200, margin=40, ground=1000.0):
    """Orthographic height field: a hemispherical pit of radius rho centred on a pixel centre."""
    n = 2 * (rho + margin) + 1
    c = rho + margin  # centre pixel (c, c)
    cam = Camera.orthographic(n, n, n)
    i, j = np.mgrid[0:n, 0:n]
    r2 = (i - c) ** 2 + (j - c) ** 2
    depth = ground + np.sqrt(np.maximum(rho * rho - r2, 0.0))
    normals = np.zeros((n, n, 3))
    normals[..., 2] = 1.0
    return depth, cam, normals, c


def test_converged_pit():
    depth, cam, normals, c = pit_scene()
    A = converged_hbao(depth, cam, HBAOParams(radius=400.0, angle_bias_deg=0.0, falloff="none"), directions=64,
                       normals=normals, pixels=np.array([[c, c]]))
    assert abs(A[0] - (1 - 1 / math.sqrt(2))) < 2e-3


def test_sampled_estimator_approaches_closed_forms():
    depth, cam, normals, c = pit_scene()
    truth = 1 - 1 / math.sqrt(2)
    pix = np.array([[c, c]])
    errors = []
    for n_dir, n_step in [(4, 4), (8, 8), (16, 16), (32, 32), (32, 96)]:
        p = HBAOParams(radius=400.0, directions=n_dir, steps=n_step, falloff="none", angle_bias_deg=0.0)
        errors.append(abs(hbao(depth, cam, p, normals=normals, pixels=pix)[0] - truth))
    assert errors[-1] < 0.01
    assert errors[-1] < errors[2] < errors[0]

    H, d = 100.0, 200
    depth, cam, normals = cliff_scene(1201, 1100, 600, H)
    pix = np.array([[600, 600 - d]])
    truth = cliff_A_finite(H, d + 0.5, 300.0)
    errors = []
    for n_dir, n_step in [(4, 4), (16, 16), (64, 96)]:
        p = HBAOParams(radius=300.0, directions=n_dir, steps=n_step, falloff="none", angle_bias_deg=0.0)
        errors.append(abs(hbao(depth, cam, p, normals=normals, pixels=pix)[0] - truth))
    assert errors[-1] < 0.01
    assert errors[-1] < errors[0]


# ----------------------------------------------------------------------------- planes

PLANE_TILTS = [0.0, 20.0, 45.0, 70.0, 80.0, 85.0]


@pytest.mark.parametrize("tilt", PLANE_TILTS)
@pytest.mark.parametrize("given", [False, True])
@pytest.mark.parametrize("ortho", [False, True])
def test_plane_has_no_false_occlusion(tilt, given, ortho):
    W, H = 64, 48
    rng = np.random.default_rng(int(tilt) + 100 * given + 1000 * ortho)
    az = rng.uniform(0, 360)
    n = tilted_normal(tilt, az)
    if ortho:
        cam = Camera.orthographic(4.0, W, H)
        depth = plane_depth(cam, n, [0, 0, -100.0])
    else:
        cam = Camera.perspective(60.0, W, H)
        depth = plane_depth(cam, n, [0, 0, -5.0])
    # Where a grazing plane lies behind the camera the pixel sees sky (background).
    depth[~(depth > 0)] = np.inf
    assert np.mean(np.isfinite(depth)) > 0.3
    normals = np.broadcast_to(n, depth.shape + (3,)) if given else None
    radius = 1.0 if not ortho else 0.5
    for params in [HBAOParams(radius=radius, angle_bias_deg=0.0, directions=8, steps=8),
                   HBAOParams(radius=radius, angle_bias_deg=0.0, directions=5, steps=12, falloff="none",
                              offscreen="skip", seed=3)]:
        A = hbao(depth, cam, params, normals=normals)
        assert np.min(A) >= 1 - 1e-6, (tilt, np.min(A))


# ----------------------------------------------------------------------------- invariances

def test_scale_invariance():
    rng = np.random.default_rng(11)
    depth, cam = random_scene(rng, H=24, W=32, background=True)
    base = HBAOParams(radius=1.5)
    A = hbao(depth, cam, base)
    assert (A < 0.99).sum() > 20
    for k in [1e-3, 1e-1, 7.0, 1e3, 1e6]:
        Ak = hbao(depth * k, cam, base.replace(radius=1.5 * k))
        np.testing.assert_allclose(Ak, A, rtol=0, atol=1e-9)


def test_determinism_and_seed():
    rng = np.random.default_rng(12)
    depth, cam = random_scene(rng, H=20, W=24)
    p = HBAOParams(radius=1.5, seed=1)
    a1 = hbao(depth, cam, p)
    a2 = hbao(depth.copy(), cam, p)
    assert a1.tobytes() == a2.tobytes()
    a3 = hbao(depth, cam, p.replace(seed=2))
    assert not np.array_equal(a1, a3)
    assert not np.array_equal(noise_texture(size=4, seed=1), noise_texture(size=4, seed=2))
    assert np.array_equal(noise_texture(size=4, seed=1), noise_texture(size=4, seed=1))


def test_noise_texture_layout():
    for size in (1, 4, 5, 64):
        t = noise_texture(size=size, seed=3)
        assert t.shape == (size, size, 2) and t.dtype == np.float64
        assert np.all(t >= 0) and np.all(t < 1)
        # multiples of 2^-16: exact in float32
        assert np.array_equal(t * 65536, np.floor(t * 65536))
        assert np.array_equal(t.astype(np.float32).astype(np.float64), t)
        # stratified: one value per interval [m, m+1) / size^2 in each channel
        for c in range(2):
            strata = np.sort(np.floor(t[..., c].ravel() * size * size))
            assert np.array_equal(strata, np.arange(size * size))


def test_float32_close_to_float64():
    rng = np.random.default_rng(13)
    depth, cam = random_scene(rng, H=30, W=40)
    p = HBAOParams(radius=1.5)
    a64 = hbao(depth, cam, p)
    a32 = hbao(depth, cam, p, dtype=np.float32)
    assert a32.dtype == np.float32
    # A float32 rounding can move a sample to the neighbouring texel; such flips are rare.
    diff = np.abs(a32.astype(np.float64) - a64)
    assert np.mean(diff < 1e-4) > 0.98
    assert np.max(diff) < 0.2


# ----------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("kwargs,name", [
    (dict(radius=-1.0), "radius"), (dict(radius=float("nan")), "radius"), (dict(radius=0.0), "radius"),
    (dict(directions=0), "directions"), (dict(steps=0), "steps"), (dict(directions=2.5), "directions"),
    (dict(angle_bias_deg=90.0), "angle_bias_deg"), (dict(angle_bias_deg=-1.0), "angle_bias_deg"),
    (dict(angle_bias_deg=float("nan")), "angle_bias_deg"), (dict(falloff="linear"), "falloff"),
    (dict(offscreen="wrap"), "offscreen"), (dict(max_radius_px=0.5), "max_radius_px"),
    (dict(noise="blue"), "noise"), (dict(background_depth=0.0), "background_depth"),
])
def test_bad_params_raise_naming_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        HBAOParams(**kwargs)


def test_bad_arrays_raise_naming_the_parameter():
    cam = Camera.perspective(60, 8, 6)
    depth = np.ones((6, 8))
    p = HBAOParams()
    with pytest.raises(ValueError, match="depth"):
        hbao(np.ones((5, 8)), cam, p)
    with pytest.raises(ValueError, match="depth"):
        hbao(np.ones((6, 8, 1)), cam, p)
    with pytest.raises(ValueError, match="depth"):
        hbao(np.ones((6, 8), dtype=bool), cam, p)
    with pytest.raises(ValueError, match="normals"):
        hbao(depth, cam, p, normals=np.ones((6, 8, 2)))
    with pytest.raises(ValueError, match="normals"):
        hbao(depth, cam, p, normals=np.ones((8, 6, 3)))
    with pytest.raises(ValueError, match="noise"):
        hbao(depth, cam, p, noise=np.ones((4, 4, 2)))
    with pytest.raises(ValueError, match="dtype"):
        hbao(depth, cam, p, dtype=np.float16)
    with pytest.raises(ValueError, match="camera"):
        hbao(depth, "camera", p)
    with pytest.raises(ValueError, match="params"):
        hbao(depth, cam, {"radius": 1.0})
    with pytest.raises(ValueError, match="pixels"):
        hbao(depth, cam, p, pixels=np.array([[6, 0]]))


def test_params_json_round_trip():
    p = HBAOParams(radius=0.3, directions=16, steps=32, angle_bias_deg=10.0, falloff="none", max_radius_px=50.0,
                   offscreen="skip", noise="none", noise_size=64, seed=9, background_depth=1e9)
    assert HBAOParams.from_json(p.to_json()) == p
    assert HBAOParams.from_json(HBAOParams().to_json()) == HBAOParams()
    with pytest.raises(ValueError, match="radiuss"):
        HBAOParams.from_dict({"radiuss": 1.0})


# ----------------------------------------------------------------------------- stages and workers

def test_stages_are_consistent_with_the_result():
    rng = np.random.default_rng(21)
    depth, cam = random_scene(rng, H=14, W=17)
    p = HBAOParams(radius=2.0, directions=5, steps=7)
    ao, st = hbao(depth, cam, p, return_stages=True)
    np.testing.assert_array_equal(ao, hbao(depth, cam, p))
    assert set(st) == set(hbao_ref.estimator.STAGES)
    assert st["wao"].shape == depth.shape + (5,)
    # A from the per-direction WAO, as step 8 says
    np.testing.assert_allclose(np.clip(1 - st["wao"].mean(axis=-1), 0, 1), ao, atol=1e-12)
    # with W = 1 the sum telescopes: WAO = a_max = sin_h - sin_t of the horizon sample
    p1 = p.replace(falloff="none")
    ao1, st1 = hbao(depth, cam, p1, return_stages=True)
    has = np.isfinite(st1["sin_h"])
    np.testing.assert_allclose(st1["wao"][has], (st1["sin_h"] - st1["sin_t"])[has], atol=1e-12)
    np.testing.assert_array_equal(st1["wao"][~has], 0)
    # positions: the slow loop's unprojection of pixel (3, 4)
    d = depth[3, 4]
    if np.isfinite(d) and d > 0:
        np.testing.assert_allclose(st["positions"][3, 4], [(4.5 - cam.cx) * d / cam.fx, -(3.5 - cam.cy) * d / cam.fy, -d])
    assert np.array_equal(st["steps"] >= 1, np.isfinite(st["positions"][..., 0]) & (st["radius_px"] >= 1))


def test_result_independent_of_workers_and_tiles(monkeypatch):
    rng = np.random.default_rng(22)
    depth, cam = random_scene(rng, H=40, W=50)
    p = HBAOParams(radius=1.5)
    ref = hbao(depth, cam, p, workers=1)
    monkeypatch.setattr(hbao_ref.tiles, "TILE", 97)
    for w in (1, 2, 3):
        assert hbao(depth, cam, p, workers=w).tobytes() == ref.tobytes()
    with pytest.raises(ValueError, match="workers"):
        hbao(depth, cam, p, workers=0)


@pytest.mark.parametrize("normal", [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.6, -0.8, 0.0), (1.0, 0.0, 1e-7)])
@pytest.mark.parametrize("given", [False, True])
def test_wall_parallel_to_view_axis_has_no_false_occlusion(normal, given):
    # A corridor wall (n.z = 0) seen in perspective: every sample on it lies in the wall, so every
    # vertical slice through a sample is the wall itself. The tangent must come from the slice
    # through the view vector, which is never degenerate for a visible surface.
    cam = Camera.perspective(70.0, 64, 48)
    n = np.array(normal) / np.linalg.norm(normal)
    depth = plane_depth(cam, n, -1.5 * n + [0, 0, -4.0])
    depth[~(depth > 0) | (depth > 1e3)] = np.inf
    assert np.mean(np.isfinite(depth)) > 0.2
    normals = np.broadcast_to(n, depth.shape + (3,)) if given else None
    for dt, tol in [(np.float64, 1e-6), (np.float32, 1e-4)]:
        A = hbao(depth, cam, HBAOParams(radius=0.5, angle_bias_deg=0.0, directions=8, steps=8), normals=normals,
                 dtype=dt)
        assert np.min(A) >= 1 - tol, (dt, np.min(A))


def test_skipping_changes_nothing(monkeypatch):
    # Pixels whose radius is under a pixel, and pixels that ran out of steps, are skipped by
    # compaction; marching them all with masks must give the same bits.
    rng = np.random.default_rng(23)
    depth, cam = random_scene(rng, H=30, W=40)
    depth[:, :8] *= 40.0  # far away: R_px < 1, nothing to march
    for p in [HBAOParams(radius=1.5, steps=12), HBAOParams(radius=1.5, offscreen="skip", angle_bias_deg=0.0),
              HBAOParams(radius=0.4, falloff="none", steps=3)]:
        fast = hbao(depth, cam, p)
        monkeypatch.setattr(hbao_ref.estimator, "COMPACT", False)
        full = hbao(depth, cam, p)
        monkeypatch.setattr(hbao_ref.estimator, "COMPACT", True)
        assert fast.tobytes() == full.tobytes()
        steps = np.minimum(p.steps, np.floor(p.radius * cam.fy / np.where(depth > 0, depth, np.inf)))
        assert np.any(steps[np.isfinite(depth) & (depth > 0)] < 1) and np.any(steps > 1)


def test_float32_addresses_every_texel_of_a_large_image():
    # Above 2**24 pixels float32 no longer holds every flat texel index: the gather must be
    # addressed in integers. A rough surface makes any neighbouring-texel mix-up visible.
    H, W = 4100, 4100
    assert H * W > 2**24
    rng = np.random.default_rng(31)
    depth = 4.0 + 0.2 * rng.random((H, W))
    cam = Camera.perspective(60.0, W, H)
    p = HBAOParams(radius=0.02, noise="none")  # R_px ~ 70-75: samples up to ~70 rows above
    rows = rng.integers(H - 30, H, 40)
    cols = rng.integers(0, W, 40)
    pix = np.stack([rows, cols], axis=1)
    a32 = hbao(depth, cam, p, pixels=pix, dtype=np.float32).astype(np.float64)
    truth = np.array([hbao_pixel(depth, cam, p, i, j, normals=None, noise=None) for i, j in pix])
    diff = np.abs(a32 - truth)
    assert np.mean(diff < 1e-4) > 0.9, diff
    assert np.max(diff) < 0.2


def _tangent_paths(prep, idx, P, n):
    from hbao_ref import pixels

    old = pixels.FAST_TANGENTS
    try:
        pixels.FAST_TANGENTS = True
        fast = prep.tangents_at(idx, n, P)
        pixels.FAST_TANGENTS = False
        slow = prep.tangents_at(idx, n, P)
    finally:
        pixels.FAST_TANGENTS = old
    return fast, slow


@pytest.mark.parametrize("name", ["bunny", "dragon", "armadillo", "blender", "synthetic", "bunny_1600"])
def test_facing_plane_tangents_equal_the_general_path(name):
    # The shared-term form of dPdu, dPdv (given normals, perspective) against the general path, every
    # value equal, on every foreground pixel of a bundled scene; and the estimator's output unchanged.
    from hbao_ref import pixels
    from hbao_ref.prepare import prepare_params
    from hbao_ref.scenes import load_scene

    d, cam, nrm = load_scene(name)
    if cam.ortho:
        pytest.skip("the shared-term form is the perspective camera's")
    p = HBAOParams(radius=0.1, angle_bias_mode="tangent", tangent="direction")
    prep = prepare_params(np.ascontiguousarray(d, dtype=np.float64), cam, p, nrm, np.float64)
    idx = np.flatnonzero(~prep.background)
    P, _, n = prep.geometry_at(idx)
    called = []
    real = pixels._facing_plane_tangents
    pixels._facing_plane_tangents = lambda *a: called.append(1) or real(*a)
    try:
        fast, slow = _tangent_paths(prep, idx, P, n)
    finally:
        pixels._facing_plane_tangents = real
    assert called and real(cam, *np.divmod(idx, cam.width), -P[2], n) is not None  # the fast form ran
    for u, v in zip(fast, slow):
        for a, b in zip(u, v):
            np.testing.assert_array_equal(a, b)
    # Normals turned away from some rays (A >= 0 there): the fast form declines, the general path answers.
    rng = np.random.default_rng(3)
    sub = idx[rng.choice(idx.size, 2000)]
    P, _, _ = prep.geometry_at(sub)
    bent = tuple(rng.normal(size=sub.size) for _ in range(3))
    length = np.sqrt(sum(c * c for c in bent))
    bent = tuple(c / length for c in bent)
    assert real(cam, *np.divmod(sub, cam.width), -P[2], bent) is None
    fast, slow = _tangent_paths(prep, sub, P, bent)
    for u, v in zip(fast, slow):
        for a, b in zip(u, v):
            np.testing.assert_array_equal(a, b)
    H, W = cam.shape
    pix = np.stack([rng.integers(0, H, 4000), rng.integers(0, W, 4000)], axis=1)
    old = pixels.FAST_TANGENTS
    try:
        outs = []
        for flag in (True, False):
            pixels.FAST_TANGENTS = flag
            outs.append(hbao(d, cam, p, normals=nrm, pixels=pix, workers=1, dtype=np.float32))
    finally:
        pixels.FAST_TANGENTS = old
    np.testing.assert_array_equal(outs[0], outs[1])
    assert np.any(outs[1] < 0.99)


@pytest.mark.parametrize("th, tw", [(1, 1), (4, 4), (3, 5), (8, 2), (6, 64)])
def test_tile_noise_reads_the_tiled_texel(th, tw):
    # The flat-index gather against the definition: texel (row mod th, col mod tw), every pixel.
    from hbao_ref.noise import tile_noise

    rng = np.random.default_rng(th * 100 + tw)
    tex = rng.random((th, tw, 2))
    rows = rng.integers(-50, 3000, size=(37, 11))
    cols = rng.integers(-50, 3000, size=(37, 11))
    u, s = tile_noise(tex, rows, cols)
    i, j = np.mod(rows, th), np.mod(cols, tw)
    np.testing.assert_array_equal(u, tex[i, j, 0])
    np.testing.assert_array_equal(s, tex[i, j, 1])
    u, s = tile_noise(tex, np.arange(5)[:, None], np.arange(7)[None, :])  # broadcasting grids
    assert u.shape == (5, 7)
    np.testing.assert_array_equal(s, tex[np.arange(5)[:, None] % th, np.arange(7)[None, :] % tw, 1])
