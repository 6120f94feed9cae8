"""Tests of the ray-traced ground truth (hbao_ref.truth) against closed forms.

Every closed form is derived in a comment (or in ``wall_accessibility``'s
docstring) and was checked by an independent i.i.d. NumPy Monte-Carlo with
4M directions and analytic ray-plane intersection (see docs/truth.md).
"""

import sys
import warnings

import numpy as np
import pytest

from hbao_ref import truth
from hbao_ref.truth import (
    TruthAO,
    orthonormal_basis,
    raytraced_ao,
    sobol_2d,
    wall_accessibility,
)

embreex = pytest.importorskip("embreex")

CASES = [(w, f) for w in ("uniform", "cosine") for f in ("none", "quadratic")]


# ---------------------------------------------------------------------------
# scene helpers
# ---------------------------------------------------------------------------


def quad(c, u, v):
    """Two triangles covering the parallelogram c +- u +- v."""
    c, u, v = (np.asarray(x, float) for x in (c, u, v))
    p = [c - u - v, c + u - v, c + u + v, c - u + v]
    return np.array([[p[0], p[1], p[2]], [p[0], p[2], p[3]]])


def wall_scene(d, R):
    """Floor z = 0 and a wall x = d.  Rays reach at most R, and the wall's
    intersection with the ball of radius R about the origin is a disk of
    radius < R, so +-4R quads are exactly 'infinite'."""
    floor = quad([0, 0, 0], [4 * R, 0, 0], [0, 4 * R, 0])
    wall = quad([d, 0, 0], [0, 4 * R, 0], [0, 0, 4 * R])
    return np.concatenate([floor, wall])


def ceiling_accessibility(a, weighting, falloff):
    """Point at height h under an infinite plane, normal towards it, a = h/R.

    A ray at angle theta from the normal hits at t = h / cos(theta), within R
    iff z = cos(theta) > a.  Uniform: z is uniform on (0, 1); cosine: density
    2z.  Occlusion:
      uniform, none:      Integral_a^1 dz = 1 - a
      cosine, none:       Integral_a^1 2z dz = 1 - a^2
      uniform, quadratic: Integral_a^1 (1 - a^2/z^2) dz = (1-a) - a^2 (1/a - 1) = (1 - a)^2
      cosine, quadratic:  Integral_a^1 2z (1 - a^2/z^2) dz = 1 - a^2 + 2 a^2 ln a
    """
    if weighting == "uniform":
        occ = 1 - a if falloff == "none" else (1 - a) ** 2
    else:
        occ = 1 - a * a if falloff == "none" else 1 - a * a + 2 * a * a * np.log(a)
    return 1 - occ


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def transform(tri, pts, nrm, rot, shift):
    return tri @ rot.T + shift, pts @ rot.T + shift, nrm @ rot.T


def tile(p, n, count):
    return np.tile(np.asarray(p, float), (count, 1)), np.tile(np.asarray(n, float), (count, 1))


# ---------------------------------------------------------------------------
# closed forms
# ---------------------------------------------------------------------------


def test_wall_closed_forms_limits():
    for w, f in CASES:
        assert wall_accessibility(0.0, weighting=w, falloff=f) == pytest.approx(0.5)
        assert wall_accessibility(1.0, weighting=w, falloff=f) == pytest.approx(1.0)
        assert wall_accessibility(2.0, weighting=w, falloff=f) == pytest.approx(1.0)
        a = np.linspace(0, 1, 101)
        A = wall_accessibility(a, weighting=w, falloff=f)
        assert np.all(np.diff(A) >= -1e-15)  # farther wall, less occlusion
    # falloff only ever reduces occlusion
    a = np.linspace(0.01, 0.99, 50)
    for w in ("uniform", "cosine"):
        assert np.all(wall_accessibility(a, weighting=w, falloff="quadratic")
                      > wall_accessibility(a, weighting=w, falloff="none"))


def test_wall_closed_forms_against_iid_numpy_mc():
    # independent check without embree: analytic ray-plane intersection
    rng = np.random.default_rng(123)
    n = 400_000
    u1, u2 = rng.random(n), rng.random(n)
    for w, f in CASES:
        z = u1 if w == "uniform" else np.sqrt(u1)
        x = np.sqrt(1 - z * z) * np.cos(2 * np.pi * u2)
        for a in (0.15, 0.55):
            with np.errstate(divide="ignore"):
                t = np.where(x > 0, a / x, np.inf)
            occ = (t < 1) * (1.0 if f == "none" else 1 - np.minimum(t, 1) ** 2)
            se = occ.std() / np.sqrt(n)
            assert abs((1 - occ.mean()) - wall_accessibility(a, weighting=w, falloff=f)) < 4 * se


@pytest.mark.parametrize("weighting,falloff", CASES)
def test_wall_matches_closed_form_within_error(weighting, falloff):
    R, a, count = 1.0, 0.3, 256
    tri = wall_scene(a * R, R)
    pts, nrm = tile([0, 0, 0], [0, 0, 1], count)
    A, se = raytraced_ao(tri, pts, nrm, radius=R, falloff=falloff, weighting=weighting,
                         samples=256, seed=1)
    At = wall_accessibility(a, weighting=weighting, falloff=falloff)
    # each point: within 4 sigma (Student-t, 7 dof: ~0.5% outside; allow 2%)
    assert np.mean(np.abs(A - At) <= 4 * se) > 0.98
    # the mean of independent points: within 4 combined sigma
    assert abs(A.mean() - At) < 4 * np.sqrt(np.sum(se**2)) / count
    assert np.all((A >= 0) & (A <= 1))


@pytest.mark.parametrize("weighting,falloff", CASES)
def test_rotated_translated_ceiling(weighting, falloff):
    # a tilted infinite plane above a point far from the origin: checks the
    # frame (Duff et al. basis), the float32 centring, and the hemisphere maps
    R, h, count = 2.0, 0.8, 128
    rng = np.random.default_rng(7)
    rot = random_rotation(rng)
    tri = quad([0, 0, h], [8 * R, 0, 0], [0, 8 * R, 0])
    tri, pts, nrm = transform(tri, *tile([0, 0, 0], [0, 0, 1], count), rot, np.array([3.0, -5.0, -40.0]))
    A, se = raytraced_ao(tri, pts, nrm, radius=R, falloff=falloff, weighting=weighting,
                         samples=128, seed=3)
    At = ceiling_accessibility(h / R, weighting, falloff)
    assert abs(A.mean() - At) < 4 * np.sqrt(np.sum(se**2)) / count
    assert np.mean(np.abs(A - At) <= 4 * se) > 0.97


def test_stderr_is_calibrated():
    # 30 seeds x 64 independent points: the reported stderr must predict the
    # actual spread of the estimates, and coverage must be Student-t like.
    from scipy import stats

    R, a, samples, K = 1.0, 0.25, 128, 8
    tri = wall_scene(a * R, R)
    At = wall_accessibility(a, weighting="uniform", falloff="none")
    pts, nrm = tile([0, 0, 0], [0, 0, 1], 64)
    As, ses = [], []
    for seed in range(30):
        A, se = raytraced_ao(tri, pts, nrm, radius=R, falloff="none", weighting="uniform",
                             samples=samples, replicas=K, seed=seed)
        As.append(A)
        ses.append(se)
    As, ses = np.array(As), np.array(ses)  # (30, 64)
    # unbiased
    assert abs(As.mean() - At) < 4 * np.sqrt(np.sum(ses**2)) / ses.size
    # spread across seeds at one point vs the reported stderr: within 0.5x-2x
    ratio_point = As[:, 0].std(ddof=1) / np.sqrt(np.mean(ses[:, 0] ** 2))
    assert 0.5 < ratio_point < 2.0
    # pooled over all 1920 estimates, much tighter
    ratio = As.std() / np.sqrt(np.mean(ses**2))
    assert 0.92 < ratio < 1.08
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.abs(As - At) / ses
    p1 = 2 * stats.t.cdf(1, K - 1) - 1  # 0.649
    p2 = 2 * stats.t.cdf(2, K - 1) - 1  # 0.914
    assert abs(np.mean(z <= 1) - p1) < 0.06
    assert abs(np.mean(z <= 2) - p2) < 0.04
    # stratification pays: the honest error is well below the i.i.d. formula
    iid = np.sqrt(At * (1 - At) / samples)
    assert As.std() < 0.6 * iid


# ---------------------------------------------------------------------------
# exact cases
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("weighting,falloff", CASES)
def test_open_space_is_exactly_one(weighting, falloff):
    R = 1.0
    tri = quad([0, 0, 0], [10, 0, 0], [0, 10, 0])
    pts = np.array([[0.0, 0, 0], [0.3, -2.0, 0], [5.0, 5.0, 0]])
    nrm = np.tile([0.0, 0, 1], (3, 1))
    A, se = raytraced_ao(tri, pts, nrm, radius=R, falloff=falloff, weighting=weighting, samples=64)
    assert np.all(A == 1.0) and np.all(se == 0.0)


@pytest.mark.parametrize("weighting", ["uniform", "cosine"])
def test_closed_box_is_exactly_zero(weighting):
    trimesh = pytest.importorskip("trimesh")
    R = 1.0
    box = trimesh.creation.box(extents=[0.5, 0.4, 0.3])  # farthest corner 0.35 < R
    tri = box.triangles
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.1, 0.1, size=(20, 3))
    nrm = rng.normal(size=(20, 3))
    A, se = raytraced_ao(tri, pts, nrm, radius=R, falloff="none", weighting=weighting, samples=64)
    assert np.all(A == 0.0) and np.all(se == 0.0)


@pytest.mark.parametrize("weighting", ["uniform", "cosine"])
def test_dome_exact(weighting):
    # every ray from the centre hits the sphere at t = rho (up to the
    # tessellation's sagitta and the origin offset): A = 0 without falloff,
    # A = 1 - (1 - (rho/R)^2) = (rho/R)^2 with quadratic falloff
    trimesh = pytest.importorskip("trimesh")
    R, rho = 1.0, 0.6
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=rho)
    floor = quad([0, 0, 0], [rho, 0, 0], [0, rho, 0])  # inside the sphere, below the hemisphere
    tri = np.concatenate([sphere.triangles, floor])
    pts, nrm = tile([0, 0, 0], [0, 0, 1], 8)
    A, se = raytraced_ao(tri, pts, nrm, radius=R, falloff="none", weighting=weighting, samples=64)
    assert np.all(A == 0.0) and np.all(se == 0.0)
    A, se = raytraced_ao(tri, pts, nrm, radius=R, falloff="quadratic", weighting=weighting, samples=64)
    np.testing.assert_allclose(A, (rho / R) ** 2, rtol=2e-3)
    assert np.all(se < 1e-4)


# ---------------------------------------------------------------------------
# API behaviour
# ---------------------------------------------------------------------------


def test_return_type_shape_and_determinism():
    R = 1.0
    tri = wall_scene(0.4, R)
    rng = np.random.default_rng(5)
    pts = np.zeros((3, 4, 3))
    pts[..., :2] = rng.uniform(-0.3, 0.3, size=(3, 4, 2))
    nrm = np.zeros((3, 4, 3))
    nrm[..., 2] = 1
    out = raytraced_ao(tri, pts, nrm, radius=R, samples=64, seed=11)
    assert isinstance(out, TruthAO)
    A, se = out
    assert A.shape == (3, 4) and se.shape == (3, 4) and A.dtype == np.float64
    assert out.A is A and out.stderr is se
    # same seed, different batching / threading: bit-identical
    A2, se2 = raytraced_ao(tri, pts, nrm, radius=R, samples=64, seed=11, batch=100, threads=1)
    np.testing.assert_array_equal(A, A2)
    np.testing.assert_array_equal(se, se2)
    # another seed: different estimates
    A3, _ = raytraced_ao(tri, pts, nrm, radius=R, samples=64, seed=12)
    assert np.any(A3 != A)
    # single point, shape (3,) -> 0-d arrays
    A0, se0 = raytraced_ao(tri, pts[0, 0], nrm[0, 0], radius=R, samples=64)
    assert A0.shape == () and se0.shape == ()
    # normals need not be unit
    A4, _ = raytraced_ao(tri, pts, 3.0 * nrm, radius=R, samples=64, seed=11)
    np.testing.assert_array_equal(A, A4)


def test_empty_inputs():
    tri = wall_scene(0.4, 1.0)
    A, se = raytraced_ao(tri, np.zeros((0, 3)), np.zeros((0, 3)), radius=1.0)
    assert A.shape == (0,) and se.shape == (0,)
    A, se = raytraced_ao(np.zeros((0, 3, 3)), np.zeros((2, 3)), np.tile([0, 0, 1.0], (2, 1)), radius=1.0)
    assert np.all(A == 1) and np.all(se == 0)


def test_explicit_offset_moves_origin():
    # with offset h/2 the ceiling is effectively at h/2: closed form with a = h/(2R)
    R, h, count = 1.0, 0.6, 128
    tri = quad([0, 0, h], [8, 0, 0], [0, 8, 0])
    pts, nrm = tile([0, 0, 0], [0, 0, 1], count)
    A, se = raytraced_ao(tri, pts, nrm, radius=R, falloff="none", samples=128, offset=h / 2)
    assert abs(A.mean() - ceiling_accessibility(h / 2 / R, "uniform", "none")) < 4 * np.sqrt(np.sum(se**2)) / count


@pytest.mark.parametrize(
    "kw",
    [
        dict(radius=0.0), dict(radius=-1.0), dict(radius=np.inf), dict(radius=True),
        dict(radius=1.0, falloff="linear"), dict(radius=1.0, weighting="lambert"),
        dict(radius=1.0, samples=60, replicas=8), dict(radius=1.0, samples=0),
        dict(radius=1.0, replicas=1, samples=4), dict(radius=1.0, offset=-1.0),
        dict(radius=1.0, batch=0), dict(radius=1.0, threads=0),
    ],
)
def test_bad_arguments(kw):
    tri = wall_scene(0.4, 1.0)
    with pytest.raises(ValueError):
        raytraced_ao(tri, np.zeros((1, 3)), np.array([[0, 0, 1.0]]), **kw)


def test_bad_arrays():
    tri = wall_scene(0.4, 1.0)
    p, n = np.zeros((2, 3)), np.tile([0, 0, 1.0], (2, 1))
    with pytest.raises(ValueError):
        raytraced_ao(tri[:, :2], p, n, radius=1.0)
    with pytest.raises(ValueError):
        raytraced_ao(tri, p, n[:1], radius=1.0)
    with pytest.raises(ValueError):
        raytraced_ao(tri, np.array([[np.nan, 0, 0], [0, 0, 0]]), n, radius=1.0)
    with pytest.raises(ValueError):
        raytraced_ao(tri, p, np.zeros((2, 3)), radius=1.0)


def test_missing_embree_message(monkeypatch):
    monkeypatch.setitem(sys.modules, "embreex", None)
    tri = wall_scene(0.4, 1.0)
    with pytest.raises(ImportError, match=r"pip install hbao-ref\[truth\]"):
        raytraced_ao(tri, np.zeros((1, 3)), np.array([[0, 0, 1.0]]), radius=1.0)


# ---------------------------------------------------------------------------
# building blocks
# ---------------------------------------------------------------------------


def test_sobol_matches_scipy_point_set():
    from scipy.stats import qmc

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = qmc.Sobol(2, scramble=False, bits=32).random_base2(8)
    ours = sobol_2d(256).astype(np.float64) / 2**32
    key = lambda a: a[np.lexsort((a[:, 1], a[:, 0]))]  # noqa: E731
    np.testing.assert_array_equal(key(ours), key(ref))


def test_scrambled_replica_is_a_net_and_uniform():
    # after Owen scramble + digital shift, 2^k points remain a (0,k,2)-net:
    # every dyadic box of area 2^-k holds exactly one point
    k = 6
    base = sobol_2d(2**k)
    rng = np.random.default_rng(0)
    s = rng.integers(0, 2**32, size=4, dtype=np.uint32)
    x = truth._owen_scramble(base[:, 0], s[0]) ^ s[2]
    y = truth._owen_scramble(base[:, 1], s[1]) ^ s[3]
    for j in range(k + 1):
        bx = (x.astype(np.uint64) >> np.uint64(32 - j)) if j else np.zeros(2**k, np.uint64)
        by = (y.astype(np.uint64) >> np.uint64(32 - (k - j))) if j < k else np.zeros(2**k, np.uint64)
        counts = np.bincount((bx * 2 ** (k - j) + by).astype(np.int64), minlength=2**k)
        assert np.all(counts == 1)
    # marginal uniformity of one point over many randomisations
    keys = rng.integers(0, 2**32, size=(20000, 2), dtype=np.uint32)
    u = truth._to_unit24(truth._owen_scramble(base[5, 0], keys[:, 0]) ^ keys[:, 1])
    assert abs(u.mean() - 0.5) < 4 * np.sqrt(1 / 12 / u.size)
    assert np.all((u > 0) & (u < 1))


def test_orthonormal_basis():
    rng = np.random.default_rng(0)
    n = rng.normal(size=(2000, 3))
    n[:5] = [[0, 0, 1], [0, 0, -1], [1, 0, 0], [0, 1e-12, -1], [0, 0, -0.0]]
    n[4] = [0, 0, -1]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    b1, b2 = orthonormal_basis(n)
    np.testing.assert_allclose(np.cross(b1, b2), n, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", b1, n), 0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(b1, axis=1), 1, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(b2, axis=1), 1, atol=1e-12)
