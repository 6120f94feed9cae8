"""Camera: builders agree with each other and with OpenGL's projection, unprojection inverts projection."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hbao_ref import Camera


def gl_project(M, X):
    """OpenGL: clip = M @ [X, 1]; NDC = clip.xyz / clip.w; pixel x = (ndc.x + 1) W/2, y = (1 - ndc.y) H/2."""
    c = M @ np.append(X, 1.0)
    return c[:3] / c[3]


def test_perspective_matches_fovy_formula_and_gl_matrix():
    cam = Camera.perspective(60.0, 640, 480)
    f = 1 / math.tan(math.radians(30))
    assert cam.fy == pytest.approx(f * 240)
    assert cam.fx == pytest.approx(cam.fy)
    assert (cam.cx, cam.cy) == (320.0, 240.0)
    # R_px = R * f_y * (H/2) / d (the seed's circle approximation), as prepare computes it
    from hbao_ref.estimator import prepare
    rpx = prepare(np.full((480, 640), 4.0), cam, radius=0.5).radius_px
    np.testing.assert_allclose(rpx, 0.5 * f * 240 / 4.0, rtol=1e-12)
    with pytest.warns(DeprecationWarning, match="radius_to_pixels"):
        assert cam.radius_to_pixels(0.5, 4.0) == pytest.approx(0.5 * f * 240 / 4.0)
    # A point projects where OpenGL's matrix (written independently here) puts it.
    n_, f_ = 0.1, 100.0
    aspect = 640 / 480
    M = np.array([[f / aspect, 0, 0, 0], [0, f, 0, 0],
                  [0, 0, (f_ + n_) / (n_ - f_), 2 * f_ * n_ / (n_ - f_)], [0, 0, -1, 0]])
    np.testing.assert_allclose(cam.projection_matrix(near=n_, far=f_), M, rtol=1e-12, atol=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(20):
        X = rng.uniform([-2, -2, -9], [2, 2, -1])
        ndc = gl_project(M, X)
        x, y, d = cam.project(*X)
        assert x == pytest.approx((ndc[0] + 1) * 640 / 2)
        assert y == pytest.approx((1 - ndc[1]) * 480 / 2)
        assert d == pytest.approx(-X[2])


@pytest.mark.parametrize("ortho", [False, True])
def test_unproject_inverts_project(ortho):
    cam = (Camera.orthographic(3.0, 50, 40) if ortho else
           Camera.from_intrinsics(55.0, 60.0, 21.3, 17.9, 50, 40))
    rng = np.random.default_rng(1)
    x, y, d = rng.uniform(0, 50, 100), rng.uniform(0, 40, 100), rng.uniform(0.5, 20, 100)
    X, Y, Z = cam.unproject(x, y, d)
    x2, y2, d2 = cam.project(X, Y, Z)
    np.testing.assert_allclose([x2, y2, d2], [x, y, d], rtol=1e-12, atol=1e-12)


def test_from_projection_off_centre_and_orthographic_round_trip():
    for cam in [Camera.from_intrinsics(300.0, 310.0, 170.0, 110.0, 320, 240), Camera.orthographic(2.0, 64, 48),
                Camera(64, 48, 30.0, 20.0, 40.0, 10.0, ortho=True)]:
        back = Camera.from_projection(cam.projection_matrix(near=0.5, far=50.0), cam.width, cam.height)
        for a in ("fx", "fy", "cx", "cy"):
            assert getattr(back, a) == pytest.approx(getattr(cam, a), rel=1e-12)
        assert back.ortho == cam.ortho
    # An off-centre frustum (glFrustum) written out by hand.
    l, r, b, t, n, f = -0.3, 0.5, -0.2, 0.4, 1.0, 10.0
    M = np.array([[2 * n / (r - l), 0, (r + l) / (r - l), 0], [0, 2 * n / (t - b), (t + b) / (t - b), 0],
                  [0, 0, -(f + n) / (f - n), -2 * f * n / (f - n)], [0, 0, -1, 0]])
    cam = Camera.from_projection(M, 200, 100)
    X = np.array([0.1, -0.05, -3.0])
    ndc = gl_project(M, X)
    x, y, _ = cam.project(*X)
    assert x == pytest.approx((ndc[0] + 1) * 100) and y == pytest.approx((1 - ndc[1]) * 50)


def test_pixel_centres_convention():
    cam = Camera.perspective(90.0, 4, 2)
    xs, ys = cam.pixel_centers()
    assert xs[0, 0] == 0.5 and ys[0, 0] == 0.5 and xs[1, 3] == 3.5 and ys[1, 3] == 1.5
    # Row 0 is the top: its centre unprojects to +Y.
    _, Y, _ = cam.unproject(xs, ys, np.ones((2, 4)))
    assert Y[0, 0] > 0 > Y[1, 0]


@pytest.mark.parametrize("fovy", [0.0, 180.0, -5.0, float("nan"), 200.0])
def test_bad_fovy(fovy):
    with pytest.raises(ValueError, match="fovy"):
        Camera.perspective(fovy, 10, 10)


def test_bad_camera_values():
    with pytest.raises(ValueError, match="width"):
        Camera.perspective(60, 0, 10)
    with pytest.raises(ValueError, match="height"):
        Camera.perspective(60, 10, 2.5)
    with pytest.raises(ValueError, match="fx"):
        Camera.from_intrinsics(-1.0, 1.0, 0, 0, 10, 10)
    with pytest.raises(ValueError, match="view_height"):
        Camera.orthographic(0.0, 10, 10)
    with pytest.raises(ValueError, match="projection"):
        Camera.from_projection(np.eye(3), 10, 10)
    with pytest.raises(ValueError, match="last row"):
        Camera.from_projection(np.eye(4) * 2, 10, 10)
    assert Camera.from_json(Camera.perspective(45, 8, 6).to_json()) == Camera.perspective(45, 8, 6)


def test_options_are_keyword_only_and_the_old_positional_form_warns():
    # issue 17: options are keyword-only; the 0.1 positional calls still work for one release, warned.
    cam = Camera.perspective(60.0, 8, 6)
    with pytest.raises(TypeError):
        Camera(8, 6, 1.0, 1.0, 4.0, 3.0, True)  # ortho is keyword-only (a dataclass field, no shim)
    assert Camera(8, 6, 1.0, 1.0, 4.0, 3.0, ortho=True).ortho
    with pytest.warns(DeprecationWarning, match="near, far"):
        old = cam.projection_matrix(0.5, 50.0)
    np.testing.assert_array_equal(old, cam.projection_matrix(near=0.5, far=50.0))
    with pytest.warns(DeprecationWarning, match="dtype"):
        xs, _ = cam.pixel_centers(np.float32)
    assert xs.dtype == np.float32
    d = np.full(cam.shape, 2.0)
    with pytest.warns(DeprecationWarning, match="dtype"):
        assert cam.eye_positions(d, np.float32).dtype == np.float32
    from hbao_ref.geometry import check_depth

    with pytest.warns(DeprecationWarning, match="camera"):
        check_depth(d, cam)
    with pytest.raises(ValueError, match="but the camera is"):
        check_depth(np.ones((2, 2)), camera=cam)  # the keyword reaches the check
