"""The GLSL port (hbao_ref.ports.glsl, shader src/hbao_ref/ports/hbao.comp) checked against the oracle.

The port computes every stage itself in float32 (unprojection from an R32F depth texture, min_diff
normals or cleaned given normals, projected radius, noise from an RG32F texture, march, tangent,
bias, recurrence, clamp/skip); the oracle is ``hbao_ref.hbao(..., dtype=np.float64)``.

How the thresholds are derived (measured numbers: docs/glsl_port.md)
---------------------------------------------------------------------
The estimator is a continuous function of its float inputs except at four kinds of decisions:
snapping ``floor(x)``/``floor(y)`` of a sample position, the step count ``floor(R_px)``, the radius
test ``r < 1`` (a jump only with ``falloff="none"``; with ``1 - r^2`` the weight is 0 there) and
min_diff's choice of the shorter one-sided difference (reconstructed normals). The recurrence
``if a > a_max`` and the bias clamp are continuous. Away from those thresholds the float32 port
differs from float64 by rounding only: per sample ``a`` carries a few float32 ulps (~1e-7; the port
forms every eye-space difference from the depth difference and the integer texel offset, so there is
no cancellation), and the recurrence telescopes, so ``|A32 - A64|`` stays at a few 1e-6 (measured
max 2.7e-6 at decided pixels over every case below). ``TOL_DECIDED = 2e-5`` is that bound with a
7x margin.

A float32 sample position differs from the float64 one by up to ~``dist * 3e-7`` px (the radius,
step and angle each carry an ulp or two): measured, every pixel off by more than ``TOL_DECIDED``
had a sample within 7.6e-7 px of a texel edge here (within 4.8e-6 px on 320x240 with R_px up to 60).
``SNAP_MARGIN_PX = 1e-4`` is 20x the latter, so a pixel
whose float64 samples are all at least 1e-4 px from every texel edge (and whose other decisions are
at least as clear, ``*_MARGIN`` below) is "decided": float32 must take the same branch everywhere
and agree to ``TOL_DECIDED``. Pixels that are not decided (0.2-1.6 % of the terrain pixels) may
flip a sample into the neighbouring texel; there the two are different, equally valid evaluations
(the float32 reference ``hbao(..., dtype=np.float32)`` flips even more of them) and the test only
requires them to be rare: the pooled 99.9th percentile of ``|A32 - A64|`` over every pixel of every
case must be <= 1e-4 (the issue's target) and the ambiguous fraction <= ``MAX_AMBIGUOUS``.

Inputs: depth is rounded to float32 before both see it (the port's input *is* an R32F texture, so
this compares arithmetic, not input quantisation; the effect of quantising float64 depth is measured
separately in docs/glsl_port.md).

Negative controls: the same comparison must reject a port run with a wrong angle bias, a wrong
falloff, pixel centres at integers (cx shifted half a pixel) and a transposed noise tile.

``HBAO_REQUIRE_GL=1`` turns "no OpenGL 4.3 EGL context" from a skip into a failure (set it in CI,
which installs Mesa's llvmpipe).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import dataclass

import numpy as np
import pytest

from hbao_ref import BlurParams, Camera, HBAOParams, hbao, noise_texture
from hbao_ref.estimator import prepare

sys.path.insert(0, os.path.dirname(__file__))
from scenes import plane_depth, random_normals, random_scene, tilted_normal  # noqa: E402

from hbao_ref.blur import cross_bilateral_blur  # noqa: E402
from hbao_ref.ports.glsl import gl_available, gl_unavailable_reason, run_glsl_blur, run_glsl_hbao  # noqa: E402

if not gl_available():
    if os.environ.get("HBAO_REQUIRE_GL"):
        raise RuntimeError(f"HBAO_REQUIRE_GL is set but the GLSL port cannot run: {gl_unavailable_reason()}")
    pytest.skip(f"no OpenGL 4.3 EGL context for the GLSL port: {gl_unavailable_reason()}", allow_module_level=True)

#: |A_glsl - A_ref64| allowed at decided pixels (measured max 2.7e-6; see the module docstring).
TOL_DECIDED = 2e-5
#: A pixel is decided if every float64 sample position is at least this far (px) from a texel edge ...
SNAP_MARGIN_PX = 1e-4
#: ... its R_px at least this far (px) from an integer (where floor(R_px) matters) ...
RPX_MARGIN_PX = 1e-4
#: ... every |r^2 - 1| at least this (falloff "none" only) ...
R2_MARGIN = 1e-5
#: ... and min_diff's two squared lengths differ by at least this fraction (reconstructed normals only).
MINDIFF_MARGIN = 1e-5
#: At most this fraction of one scene's pixels may be undecided. Orthographic scenes have one R_px
#: and a 4x4 noise tile, so their sample offsets repeat in 16 classes of pixels and the undecided
#: fraction comes in multiples of 1/16 (measured 6.25 % on the 30-degree plane); perspective
#: scenes measured <= 1.5 %, orthographic terrain 1.6 %.
MAX_AMBIGUOUS = 0.2
#: ... and of all pixels of all cases together.
MAX_AMBIGUOUS_POOLED = 0.03
#: Pooled over every case: 99.9th percentile and fraction above 1e-4 (the issue's targets).
P999_MAX = 1e-4
FRAC_ABOVE_1E4_MAX = 1e-3


# ----------------------------------------------------------------------------- scenes


def f32_exact(d):
    with np.errstate(over="ignore", invalid="ignore"):
        return np.asarray(d, dtype=np.float32).astype(np.float64)


def terrain(H=120, W=160, ortho=False, seed=0):
    """A smooth rolling terrain with a raised disc (a depth step), mild noise and a patch of sky."""
    rng = np.random.default_rng(seed)
    cam = Camera.orthographic(6.0, W, H) if ortho else Camera.perspective(60.0, W, H)
    i, j = np.mgrid[0:H, 0:W]
    d = 4 + 0.4 * np.sin(j / 7.0 + 1) * np.cos(i / 5.0) + 0.25 * np.sin(i / 3.1 + j / 4.3) + 0.02 * i
    d += np.where((j - W * 0.6) ** 2 + (i - H * 0.4) ** 2 < (H * 0.15) ** 2, -0.8, 0.0)
    d += 0.01 * rng.standard_normal((H, W))
    d[:3, :5] = np.inf
    return f32_exact(d), cam


def tilted_plane(tilt, ortho, H=48, W=64):
    n = tilted_normal(tilt, 20.0)
    cam = Camera.orthographic(4.0, W, H) if ortho else Camera.perspective(60.0, W, H)
    d = plane_depth(cam, n, [0, 0, -5.0])
    d[~(d > 0)] = np.inf
    return f32_exact(d), cam, np.broadcast_to(n, d.shape + (3,))


# ----------------------------------------------------------------------------- decision margins


def decision_margins(depth, cam, p: HBAOParams, normals=None, noise=None) -> dict:
    """Per pixel (float64, from the reference's own set-up): distance of each discontinuous decision
    of the estimator from its threshold (np.inf where the decision does not arise)."""
    H, W = cam.shape
    prep = prepare(depth, cam, radius=p.radius, normals=normals, background_depth=p.background_depth,
                   max_radius_px=p.max_radius_px)
    rpx = prep.radius_px
    ns = np.minimum(p.steps, np.floor(rpx)).astype(np.int64)
    live = ns >= 1
    out = {}
    # floor(R_px) (and R_px < 1) only matters while R_px < steps + 1.
    near = np.abs(rpx - np.round(rpx))
    out["rpx"] = np.where(~prep.background.reshape(rpx.shape) & (rpx < p.steps + 1), near, np.inf)
    if noise is not None:
        tile = np.asarray(noise, dtype=np.float64)
    elif p.noise == "none":
        tile = np.zeros((1, 1, 2))
    else:
        tile = noise_texture(size=p.noise_size, seed=p.seed)
    i, j = np.mgrid[0:H, 0:W]
    u = tile[i % tile.shape[0], j % tile.shape[1], 0]
    s = tile[i % tile.shape[0], j % tile.shape[1], 1]
    step = rpx / (ns + 1)
    snap = np.full((H, W), np.inf)
    r2m = np.full((H, W), np.inf)
    positions = np.stack(prep.geometry_at(np.arange(depth.size))[0], axis=-1).reshape(depth.shape + (3,))
    Pn = positions / p.radius
    for k in range(p.directions):
        th = 2 * math.pi * (k + u) / p.directions
        c, sn = np.cos(th), -np.sin(th)
        for m in range(p.steps):
            act = live & (ns > m)
            dist = (m + 1 + s) * step
            x = j + 0.5 + dist * c
            y = i + 0.5 + dist * sn
            snap = np.where(act, np.minimum(snap, np.minimum(np.abs(x - np.round(x)), np.abs(y - np.round(y)))), snap)
            if p.falloff == "none":
                col = np.clip(np.floor(x), 0, W - 1).astype(np.int64)
                row = np.clip(np.floor(y), 0, H - 1).astype(np.int64)
                D = Pn[row, col] - Pn
                r2 = np.sum(D * D, axis=-1)
                ok = act & np.isfinite(r2)
                r2m = np.where(ok, np.minimum(r2m, np.abs(np.where(ok, r2, 0) - 1)), r2m)
    out["snap"] = snap
    out["r2"] = r2m
    md = np.full((H, W), np.inf)
    if normals is None:
        Pp = np.pad(positions, ((1, 1), (1, 1), (0, 0)), constant_values=np.nan)
        C = Pp[1:-1, 1:-1]
        for (ai, aj), (bi, bj) in (((1, 2), (1, 0)), ((0, 1), (2, 1))):  # (right, left), (up, down)
            fa = Pp[ai:ai + H, aj:aj + W] - C
            fb = C - Pp[bi:bi + H, bj:bj + W]
            la, lb = np.sum(fa * fa, -1), np.sum(fb * fb, -1)
            with np.errstate(invalid="ignore", divide="ignore"):
                rel = np.abs(la - lb) / np.maximum(la, lb)
                # A tie only matters if the two differences point different ways: the normal then
                # jumps by about that angle, which moves every sin t, and A, by about as much. On a
                # plane they are parallel (up to depth rounding) and either choice gives its normal.
                sin_ab = np.linalg.norm(np.cross(fa, fb), axis=-1) / np.sqrt(la * lb)
            rel = np.where(sin_ab > TOL_DECIDED / 2, rel, np.inf)
            md = np.where(np.isfinite(rel), np.minimum(md, rel), md)
    out["mindiff"] = md
    return out


def ambiguous_mask(margins: dict) -> np.ndarray:
    return ((margins["snap"] < SNAP_MARGIN_PX) | (margins["rpx"] < RPX_MARGIN_PX)
            | (margins["r2"] < R2_MARGIN) | (margins["mindiff"] < MINDIFF_MARGIN))


# ----------------------------------------------------------------------------- comparison


@dataclass
class Report:
    name: str
    err: np.ndarray  # |A_glsl - A_ref| per pixel
    ambiguous: np.ndarray  # bool per pixel

    @property
    def decided_max(self) -> float:
        e = self.err[~self.ambiguous]
        return float(e.max()) if e.size else 0.0

    @property
    def n_decided_bad(self) -> int:
        return int(np.count_nonzero(self.err[~self.ambiguous] > TOL_DECIDED))

    @property
    def ambiguous_fraction(self) -> float:
        return float(np.mean(self.ambiguous))

    @property
    def ok(self) -> bool:
        return self.n_decided_bad == 0 and self.ambiguous_fraction <= MAX_AMBIGUOUS

    def row(self) -> str:
        e = self.err
        return (f"| {self.name} | {e.max():.1e} | {np.sqrt(np.mean(e * e)):.1e} | {np.quantile(e, 0.999):.1e} | "
                f"{np.mean(e > 1e-4):.2%} | {self.decided_max:.1e} | {self.ambiguous_fraction:.2%} |")


def compare(name, depth, cam, p, *, normals=None, noise=None, glsl_params=None, glsl_camera=None, glsl_noise=None):
    ref = hbao(depth, cam, p, normals=normals, noise=noise, dtype=np.float64)
    g = run_glsl_hbao(depth, glsl_camera or cam, glsl_params or p, normals=normals,
                      noise=noise if glsl_noise is None else glsl_noise)
    assert g.dtype == np.float32 and g.shape == cam.shape
    amb = ambiguous_mask(decision_margins(depth, cam, p, normals=normals, noise=noise))
    return Report(name, np.abs(g.astype(np.float64) - ref), amb), g, ref


def _assert_ok(rep: Report):
    assert rep.n_decided_bad == 0, (
        f"{rep.name}: {rep.n_decided_bad} decided pixels differ by more than {TOL_DECIDED} "
        f"(max {rep.decided_max:.3e})")
    assert rep.ambiguous_fraction <= MAX_AMBIGUOUS, (rep.name, rep.ambiguous_fraction)


# ----------------------------------------------------------------------------- cases

_SMALL_PARAMS = [
    dict(falloff=f, angle_bias_deg=b, offscreen=o, noise=nz)
    for f in ("quadratic", "none") for b in (0.0, 30.0) for o in ("clamp", "skip") for nz in ("texture", "none")
]


def small_cases():
    rng = np.random.default_rng(2024)
    for ortho in (False, True):
        for given in (False, True):
            for bgd in (math.inf, 40.0):
                d, cam = random_scene(rng, ortho=ortho)
                d = f32_exact(d)
                normals = random_normals(rng, d.shape) if given else None
                for kw in _SMALL_PARAMS:
                    p = HBAOParams(radius=float(rng.uniform(0.8, 2.0)), directions=int(rng.integers(3, 9)),
                                   steps=int(rng.integers(2, 8)), background_depth=bgd,
                                   seed=int(rng.integers(0, 100)), **kw)
                    name = f"small {'ortho' if ortho else 'persp'} {'given' if given else 'recon'} bg={bgd} {kw}"
                    yield name, d, cam, p, normals


TERRAIN_PARAMS = [
    ("quadratic, bias 30, clamp, noise", dict()),
    ("none, bias 0, clamp, noise", dict(falloff="none", angle_bias_deg=0.0)),
    ("quadratic, bias 0, skip, no noise", dict(angle_bias_deg=0.0, offscreen="skip", noise="none")),
    ("none, bias 30, skip, 8x8 noise seed 3", dict(falloff="none", offscreen="skip", noise_size=8, seed=3)),
]


def terrain_cases():
    for ortho in (False, True):
        d, cam = terrain(ortho=ortho)
        for given in (False, True):
            normals = None
            if given:
                # Given normals: the reference's own reconstruction, perturbed, with a few bad ones
                # (NaN, zero, tiny, reversed, huge) that the cleaning rule must handle.
                rng = np.random.default_rng(7 + ortho)
                normals = np.stack(prepare(d, cam, radius=1.0).geometry_at(np.arange(d.size))[2], axis=-1).reshape(
                    d.shape + (3,)) + 0.05 * rng.standard_normal(d.shape + (3,))
                normals[5, 5] = np.nan
                normals[6, 6] = 0.0
                normals[7, 7] = (1e-8, 0, 0)
                normals[8, 8] *= -1
                normals[9, 9] *= 1e20
            for label, kw in TERRAIN_PARAMS[::2] if given else TERRAIN_PARAMS:
                p = HBAOParams(radius=0.8, directions=8, steps=6, **kw)
                name = f"terrain 160x120 {'ortho' if ortho else 'persp'} {'given' if given else 'recon'}: {label}"
                yield name, d, cam, p, normals


def flip_cases():
    """Larger radii and rescaled depth: where float32 flips a sample across a texel edge (measured: 0-1 px each)."""
    d, cam = terrain()
    for k in (1e-3, 1e4):  # the same terrain scaled (scale invariance), depth re-rounded to float32
        p = HBAOParams(radius=0.8 * k, directions=8, steps=6)
        yield f"terrain 160x120 persp recon, depth and R x {k:g}", f32_exact(d * k), cam, p, None
    d, cam = terrain(seed=3)
    p = HBAOParams(radius=2.0, directions=16, steps=8, falloff="none", angle_bias_deg=0.0)
    yield "terrain 160x120 persp recon, R_px 40-60, N=16, steps=8, none, bias 0", d, cam, p, None


def plane_cases():
    for ortho in (False, True):
        for tilt in (30.0, 60.0, 85.0):
            d, cam, n = tilted_plane(tilt, ortho)
            for given in (False, True):
                # ortho R_px = 0.55 * 12 = 6.6: not an integer (an integer R_px is a floor() tie)
                p = HBAOParams(radius=0.55 if ortho else 1.0, directions=8, steps=8, angle_bias_deg=0.0)
                name = f"plane {tilt:.0f} deg {'ortho' if ortho else 'persp'} {'given' if given else 'recon'}"
                yield name, d, cam, p, (n if given else None)


# ----------------------------------------------------------------------------- tests

_POOLED: list[np.ndarray] = []
_POOLED_AMB: list[np.ndarray] = []


_GROUPS = {"small": small_cases, "terrain": terrain_cases, "flip": flip_cases, "plane": plane_cases}


@pytest.mark.parametrize("group", list(_GROUPS))
def test_port_matches_reference(group):
    cases = _GROUPS[group]()
    n = 0
    for name, d, cam, p, normals in cases:
        rep, g, ref = compare(name, d, cam, p, normals=normals)
        _assert_ok(rep)
        bg = ~np.isfinite(d) | ~(d > 0) | (d >= p.background_depth)
        assert np.all(g[bg] == 1.0), name
        assert np.all((g >= 0) & (g <= 1)), name
        _POOLED.append(rep.err.ravel())
        _POOLED_AMB.append(rep.ambiguous.ravel())
        n += 1
    assert n > 0


def test_pooled_percentiles():
    """The issue's targets over every pixel of every case (ambiguous pixels included)."""
    if not _POOLED:
        for gen in _GROUPS.values():
            for name, d, cam, p, normals in gen():
                rep = compare(name, d, cam, p, normals=normals)[0]
                _POOLED.append(rep.err.ravel())
                _POOLED_AMB.append(rep.ambiguous.ravel())
    e = np.concatenate(_POOLED)
    assert np.mean(np.concatenate(_POOLED_AMB)) <= MAX_AMBIGUOUS_POOLED
    assert np.quantile(e, 0.999) <= P999_MAX, np.quantile(e, 0.999)
    assert np.mean(e > 1e-4) <= FRAC_ABOVE_1E4_MAX, np.mean(e > 1e-4)


def test_planes_have_no_false_occlusion():
    """The reference's plane property holds in the port too (exact normals; every pixel)."""
    for ortho in (False, True):
        for tilt in (30.0, 60.0, 85.0):
            d, cam, n = tilted_plane(tilt, ortho)
            p = HBAOParams(radius=0.5 if ortho else 1.0, directions=8, steps=8, angle_bias_deg=0.0)
            g = run_glsl_hbao(d, cam, p, normals=n)
            assert g.min() >= 1 - 2e-5, (ortho, tilt, g.min())


def test_explicit_noise_tile_and_max_radius():
    d, cam = terrain(60, 80, seed=4)
    rng = np.random.default_rng(3)
    tile = np.floor(rng.random((3, 5, 2)) * 2**16) / 2**16  # a non-square tile, float32-exact
    p = HBAOParams(radius=1.5, directions=7, steps=9, max_radius_px=12.5)
    rep, _, _ = compare("noise 3x5 tile, max_radius_px 12.5", d, cam, p, noise=tile)
    _assert_ok(rep)


@pytest.mark.parametrize("wrong", ["bias", "falloff", "pixel_centre", "noise_transposed", "steps"])
def test_comparison_detects_wrong_port(wrong):
    """The comparison can fail: a port with one deliberate mistake is rejected."""
    d, cam = terrain(60, 80, seed=1)
    p = HBAOParams(radius=0.8, directions=6, steps=6, angle_bias_deg=0.0, noise_size=4, seed=5)
    kw = {}
    if wrong == "bias":
        kw["glsl_params"] = p.replace(angle_bias_deg=30.0)
    elif wrong == "falloff":
        kw["glsl_params"] = p.replace(falloff="none")
    elif wrong == "steps":
        kw["glsl_params"] = p.replace(steps=5)
    elif wrong == "pixel_centre":  # pixel centres at integers: the classic half-pixel bug
        kw["glsl_camera"] = Camera(cam.width, cam.height, cam.fx, cam.fy, cam.cx + 0.5, cam.cy + 0.5, ortho=cam.ortho)
    elif wrong == "noise_transposed":  # (j, i) instead of (i, j)
        tile = noise_texture(size=4, seed=5)
        kw["noise"] = tile
        kw["glsl_noise"] = tile.transpose(1, 0, 2)
    rep, _, _ = compare(f"wrong {wrong}", d, cam, p, **kw)
    assert not rep.ok
    assert rep.n_decided_bad > 0.2 * rep.err.size, (wrong, rep.n_decided_bad)


# ----------------------------------------------------------------------------- port conventions (issue 13)

from hbao_ref.reference import accessibility  # noqa: E402  (the slow loop, every switch, either estimator)

#: Each switch of HBAOParams on its own and in the SDK's combinations (the presets are tested separately).
SWITCHES = [
    dict(angle_bias_mode="tangent"),
    dict(tangent="direction"),
    dict(tangent="direction", angle_bias_mode="tangent"),
    dict(snapping="step"),
    dict(offscreen="edge_depth"),
    dict(step_count="sdk"),
    dict(step_count="sdk", max_radius_px=2.0),  # R_px is 3-5 here: M = 2 cuts the step count
    dict(sky_depth=4.2),
    dict(contrast=1.7),
    dict(tangent="direction", snapping="step", offscreen="edge_depth", sky_depth=4.2),
]


def conventions_scenes():
    """Small scenes (the slow loop is pure Python): the terrain with a larger patch of sky, perspective
    and orthographic, reconstructed and given normals."""
    for ortho in (False, True):
        d, cam = terrain(24, 32, ortho=ortho, seed=5)
        d = d.copy()
        d[:6, :10] = np.inf
        yield f"{'ortho' if ortho else 'persp'} recon", d, cam, None
    d, cam = terrain(24, 32, seed=6)
    n = np.stack(prepare(d, cam, radius=1.0).geometry_at(np.arange(d.size))[2], axis=-1).reshape(d.shape + (3,))
    n = n + 0.05 * np.random.default_rng(11).standard_normal(n.shape)
    yield "persp given", d, cam, n


def _slow_reference(d, cam, p, normals=None):
    tile = None if p.noise == "none" else noise_texture(size=p.noise_size, seed=p.seed)
    return accessibility(d, cam, p, normals=normals, noise=tile)


def _assert_float32_agreement(name, g, ref):
    """float32 agreement as the port's other tests hold it: TOL_DECIDED everywhere but a snapping flip
    in at most 0.1 % of the pixels (none was measured), and the RMSE at the rounding level."""
    e = np.abs(g.astype(np.float64) - ref)
    n_bad = int(np.count_nonzero(e > TOL_DECIDED))
    assert n_bad <= 1e-3 * e.size, (name, n_bad, e.max())
    assert np.sqrt(np.mean(e * e)) <= 1e-6, (name, np.sqrt(np.mean(e * e)))
    return e


@pytest.mark.parametrize("switch", SWITCHES, ids=lambda sw: ",".join(f"{k}={v}" for k, v in sw.items()))
def test_port_conventions_switch_matches_reference(switch):
    """Every switch of HBAOParams, uniforms of hbao.comp, equals the slow reference loop and the NumPy
    estimator in float32; and the switch changes the reference there (so a port that ignored it would fail)."""
    moved = 0.0
    for name, d, cam, normals in conventions_scenes():
        # bias 10 deg: the bias modes differ (at 0 they coincide), and off-screen samples still rise
        p = HBAOParams(radius=0.8, directions=6, steps=5, angle_bias_deg=10.0, **switch)
        ref = _slow_reference(d, cam, p, normals)
        g = run_glsl_hbao(d, cam, p, normals=normals)
        _assert_float32_agreement(f"{switch} {name}", g, ref)
        _assert_float32_agreement(f"{switch} {name} (hbao)", g, hbao(d, cam, p, normals=normals))
        base = _slow_reference(d, cam, HBAOParams(radius=0.8, directions=6, steps=5, angle_bias_deg=10.0), normals)
        moved = max(moved, float(np.max(np.abs(ref - base))))
    assert moved > 100 * TOL_DECIDED, (switch, moved)


@pytest.mark.parametrize("preset", ["sdk_normal", "sdk_quality", "dx11"])
def test_port_presets_match_reference(preset):
    cut = 0.0
    for name, d, cam, normals in conventions_scenes():
        refs = []
        for extra in (dict(), dict(max_radius_px=2.0)):  # R_px is 3-5 here: M = 2 cuts the step count
            p = HBAOParams.preset(preset, radius=0.8, **extra)
            refs.append(_slow_reference(d, cam, p, normals))
            g = run_glsl_hbao(d, cam, p, normals=normals)
            _assert_float32_agreement(f"{preset} {extra} {name}", g, refs[-1])
            _assert_float32_agreement(f"{preset} {extra} {name} (hbao)", g, hbao(d, cam, p, normals=normals))
        cut = max(cut, float(np.max(np.abs(refs[0] - refs[1]))))
    assert cut > 100 * TOL_DECIDED, (preset, cut)


@pytest.mark.parametrize("bug", ["BUG_ANGLE_CLAMP", "BUG_EDGE_CLAMP", "BUG_NO_BIAS", "BUG_FLIP_Y"])
def test_deliberate_bugs_depart_from_the_sdk_preset(bug):
    """The #define'd bugs of hbao.comp change the port's output (the negative controls of docs/porting.md)."""
    d, cam, normals = next(conventions_scenes())[1:]
    steep, cam_s, _ = tilted_plane(75.0, False, H=24, W=32)  # tangents beyond 90 - bias: BUG_ANGLE_CLAMP
    n_off = 0
    for depth, camera in ((d, cam), (steep, cam_s)):
        p = HBAOParams.preset("sdk_normal", radius=0.8)
        ref = _slow_reference(depth, camera, p, None)
        assert np.abs(run_glsl_hbao(depth, camera, p) - ref).max() <= TOL_DECIDED
        n_off += int(np.count_nonzero(np.abs(run_glsl_hbao(depth, camera, p, bugs=(bug,)) - ref) > 1e-3))
    assert n_off >= 5, (bug, n_off)
    with pytest.raises(ValueError, match="bugs"):
        run_glsl_hbao(d, cam, p, bugs=("BUG_NOPE",))


def test_port_stage_dump_matches_reference_stages():
    """The shader's own stages (stages=True) are the reference's (docs/stages.md), in float32."""
    d, cam = terrain(24, 32, seed=5)
    p = HBAOParams(radius=0.8, directions=6, steps=5)
    ao, st = run_glsl_hbao(d, cam, p, stages=True)
    _, ref = hbao(d, cam, p, return_stages=True)
    np.testing.assert_array_equal(ao, run_glsl_hbao(d, cam, p))
    fg = np.isfinite(ref["positions"][..., 2])
    assert np.array_equal(np.isnan(st["positions"][..., 2]), ~fg) and np.isnan(st["normals"][~fg]).all()
    np.testing.assert_allclose(st["positions"][fg], ref["positions"][fg], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(st["normals"][fg], ref["normals"][fg], atol=1e-4)
    np.testing.assert_allclose(st["radius_px"], ref["radius_px"], rtol=1e-6)
    np.testing.assert_array_equal(st["steps"], ref["steps"])
    np.testing.assert_array_equal(st["rotation"], ref["rotation"])
    np.testing.assert_array_equal(st["jitter"], ref["jitter"])
    np.testing.assert_allclose(st["wao"], ref["wao"], atol=TOL_DECIDED)
    assert st["wao"].shape == ref["wao"].shape and np.ptp(ref["wao"]) > 0.1


# ----------------------------------------------------------------------------- issue 13, "Done when"

BUNNY = os.path.join(os.path.dirname(__file__), "..", "data", "bunny")


def _cli(*args):
    import subprocess

    return subprocess.run([sys.executable, "-m", "hbao_ref", *map(str, args)], capture_output=True, text=True)


@pytest.fixture(scope="module")
def sdk_demo(tmp_path_factory):
    """The bunny with the SDK's normal-mode preset, and hbao-ref's reference made by the real CLI
    (``hbao-ref ao --params sdk.json --dump-stages``), once for the tests below."""
    from hbao_ref.io import load_camera, read_depth

    tmp = tmp_path_factory.mktemp("sdk_demo")
    cam = load_camera(os.path.join(BUNNY, "camera.json")).camera
    depth = read_depth(os.path.join(BUNNY, "depth.exr"), camera=cam)
    p = HBAOParams.preset("sdk_normal", radius=0.25)
    (tmp / "sdk.json").write_text(p.to_json())
    recompute = ["--depth", os.path.join(BUNNY, "depth.exr"), "--camera", os.path.join(BUNNY, "camera.json"),
                 "--params", tmp / "sdk.json", "--stage", "raw_ao"]
    r = _cli("ao", "--depth", os.path.join(BUNNY, "depth.exr"), "--camera", os.path.join(BUNNY, "camera.json"),
             "--params", tmp / "sdk.json", "--no-blur", "-o", tmp / "ref.exr", "--dump-stages", tmp / "ref_stages",
             "--quiet")
    assert r.returncode == 0, r.stderr
    return depth, cam, p, recompute, tmp / "ref_stages"


def _port_files(tmp_path, tag, depth, cam, p, bugs=()):
    """The port's outputs as a port author writes them: its AO as an EXR, its own stages as a dump."""
    from hbao_ref.io import write_ao_exr
    from hbao_ref.stages_io import write_stages

    ao, st = run_glsl_hbao(depth, cam, p, stages=True, bugs=bugs)
    write_ao_exr(tmp_path / f"{tag}.exr", ao)
    write_stages(tmp_path / f"{tag}_stages", st)
    return tmp_path / f"{tag}.exr", tmp_path / f"{tag}_stages"


def test_done_when_sdk_port_matches_to_float32(tmp_path, sdk_demo):
    """(a) The GLSL port set to the SDK's conventions (preset sdk_normal) matches hbao-ref on the bunny:
    RMSE <= 1e-4 and <= 0.1 % of the pixels off by more than 1e-2, `hbao-ref compare` exit 0, on real
    EXR files, image and stage dump alike. With hbao-ref's own defaults instead, the same port fails."""
    depth, cam, p, recompute, ref_stages = sdk_demo
    exr, dump = _port_files(tmp_path, "port", depth, cam, p)
    r = _cli("compare", exr, *recompute, "--tolerance", "1e-2", "--max-fraction", "1e-3", "--json", tmp_path / "r.json")
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["region"] == "foreground" and rep["n_pixels"] == int(np.isfinite(depth).sum())
    assert rep["rmse"] <= 1e-4 and rep["frac_beyond"] <= 1e-3, rep
    r = _cli("compare", dump, ref_stages)
    assert r.returncode == 0, r.stdout + r.stderr
    # the conventions matter: the same port against hbao-ref's defaults is beyond tolerance
    (tmp_path / "defaults.json").write_text(HBAOParams(radius=0.25, directions=16, steps=8).to_json())
    r = _cli("compare", exr, *recompute[:-4], "--params", tmp_path / "defaults.json", "--stage", "raw_ao",
             "--tolerance", "1e-2", "--max-fraction", "1e-3")
    assert r.returncode == 1, r.stdout


@pytest.mark.parametrize("bug", ["BUG_ANGLE_CLAMP", "BUG_NO_BIAS", "BUG_FLIP_Y"])
def test_done_when_deviating_port_is_named(tmp_path, sdk_demo, bug):
    """(b) A port that deviates (a wrong clamp, a missing bias, a flipped axis) is reported with exit 1, with
    its worst pixels and the first departing stage named (wao: the port dumps no sin_t, sin_h, a_max)."""
    depth, cam, p, recompute, ref_stages = sdk_demo
    exr, dump = _port_files(tmp_path, "bug", depth, cam, p, bugs=(bug,))
    # the reference file lies in hbao-ref's stage dump: its positions give the foreground
    r = _cli("compare", exr, ref_stages / "raw_ao.exr", "--tolerance", "1e-2", "--max-fraction", "1e-3",
             "--json", tmp_path / "r.json")
    assert r.returncode == 1, r.stdout + r.stderr
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["region"] == "foreground" and rep["n_pixels"] == int(np.isfinite(depth).sum())
    assert rep["frac_beyond"] > 1e-2 and len(rep["worst"]) == 10 and "worst pixels" in r.stdout
    r = _cli("compare", dump, ref_stages)
    assert r.returncode == 1, r.stdout
    assert "first stage that departs: wao" in r.stdout and "positions" in r.stdout, r.stdout
    for ok in ("positions", "radius_px", "steps", "rotation", "jitter"):  # what the port still gets right
        assert f"{ok} " in r.stdout and not any(line.startswith(ok) and "FAIL" in line for line in r.stdout.splitlines())


def test_done_when_edge_clamp_bug_is_shown_at_the_border(tmp_path, sdk_demo):
    """A bug that moves only a few border pixels (the edge texel clamped one short) stays within the
    demonstration's pass rule (<= 0.1 % of the pixels beyond 1e-2), but the comparison shows where it is:
    with a strict rule it fails, and every pixel beyond 1e-3 lies near the image border."""
    depth, cam, p, recompute, ref_stages = sdk_demo
    exr, dump = _port_files(tmp_path, "bug", depth, cam, p, bugs=("BUG_EDGE_CLAMP",))
    r = _cli("compare", exr, ref_stages / "raw_ao.exr", "--tolerance", "1e-3", "--worst", "50",
             "--json", tmp_path / "r.json")
    assert r.returncode == 1, r.stdout + r.stderr
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["n_beyond"] > 0
    from hbao_ref.comparison import load_image

    H, W = depth.shape
    rpx = 0.25 * cam.fy / np.nanmin(np.where(np.isfinite(depth), depth, np.nan))  # the largest projected radius
    i, j = np.nonzero(np.abs(load_image(exr) - load_image(ref_stages / "raw_ao.exr")) > 1e-3)
    assert i.size == rep["n_beyond"]
    assert np.all(np.minimum.reduce([i, j, H - 1 - i, W - 1 - j]) <= rpx + 2), (i, j)


@pytest.mark.parametrize("case", ["13_preset_sdk_normal", "14_preset_sdk_quality", "15_preset_dx11",
                                  "17_preset_gl_ssao", "18_preset_gl_ssao_cacheaware", "19_preset_hbao_plus"])
def test_port_matches_the_preset_golden_cases(tmp_path, case):
    """The GLSL port, given a preset golden case's files (depth, camera, params, noise, normals), writes an EXR that
    `hbao-ref compare` passes against the case's committed raw_ao at float32 tolerance."""
    from hbao_ref.io import load_camera, read_depth, read_exr, read_normals, write_ao_exr

    d = os.path.join(os.path.dirname(__file__), "..", "data", "golden", case)
    cam = load_camera(os.path.join(d, "camera.json")).camera
    depth = read_depth(os.path.join(d, "depth.exr"), camera=cam)
    from pathlib import Path

    p = HBAOParams.from_json(Path(d, "params.json").read_text(encoding="utf-8"))
    assert json.loads(Path(d, "case.json").read_text(encoding="utf-8"))["resolution"] == "full"
    chans = read_exr(os.path.join(d, "noise.exr"))
    noise = np.stack([chans["R"], chans["G"]], axis=-1)
    normals = None
    if Path(d, "normals.exr").is_file():  # given normals (the quality-mode case)
        normals = read_normals(os.path.join(d, "normals.exr"), depth=depth, camera=cam)
    write_ao_exr(tmp_path / "port.exr", run_glsl_hbao(depth, cam, p, normals=normals, noise=noise))
    r = _cli("compare", tmp_path / "port.exr", os.path.join(d, "stages", "raw_ao.exr"), "--tolerance", "1e-4",
             "--json", tmp_path / "r.json")
    assert r.returncode == 0, r.stdout
    assert json.loads((tmp_path / "r.json").read_text())["region"] == "foreground"


# ----------------------------------------------------------------------------- the N.V estimator (HBAO+ lineage)

#: The lineage's fields on their own and in the presets' combinations (docs/algorithm.md, N1-N6); each
#: must change the result, so a port that ignored a uniform would fail.
NDOTV_SWITCHES = [
    dict(preset="gl_ssao"),
    dict(preset="gl_ssao_cacheaware"),
    dict(preset="hbao_plus"),
    dict(preset="hbao_plus", small_scale_ao=0.4, large_scale_ao=1.6),
    dict(preset="hbao_plus", offscreen="clamp"),
    dict(preset="hbao_plus", offscreen="skip"),
    dict(preset="gl_ssao", falloff="none"),
    dict(preset="gl_ssao", march_start="step"),
    dict(preset="gl_ssao", step_count="floor", march_radius_scale=1.0),
    dict(preset="gl_ssao_cacheaware", step_count="sdk", max_radius_px=6.0, march_radius_scale=1.0),
    dict(preset="gl_ssao", power=3.0, contrast=1.4),
    dict(preset="gl_ssao_cacheaware", sky_depth=None),
]


def _ndotv_params(sw, **extra):
    sw = dict(sw)
    name = sw.pop("preset")
    kw = dict(radius=0.8, sky_depth=4.2)
    kw.update(sw)
    kw.update(extra)
    return HBAOParams.preset(name, **kw)


@pytest.mark.parametrize("switch", NDOTV_SWITCHES, ids=lambda sw: ",".join(f"{k}={v}" for k, v in sw.items()))
def test_ndotv_port_matches_the_oracle(switch):
    """Every field of the N.V estimator, a uniform of hbao.comp, equals hbao(dtype=float64) at float32
    tolerance on small scenes (perspective, orthographic, given normals), and changes the result there."""
    moved = 0.0
    for name, d, cam, normals in conventions_scenes():
        p = _ndotv_params(switch)
        ref = hbao(d, cam, p, normals=normals)
        _assert_float32_agreement(f"{switch} {name}", run_glsl_hbao(d, cam, p, normals=normals), ref)
        if len(switch) > 1:  # a field on top of a preset: it must move the result away from the preset
            base = hbao(d, cam, _ndotv_params({"preset": switch["preset"]}), normals=normals)
            moved = max(moved, float(np.max(np.abs(ref - base))))
    assert len(switch) == 1 or moved > 100 * TOL_DECIDED, (switch, moved)


@pytest.mark.parametrize("preset", ["gl_ssao", "gl_ssao_cacheaware", "hbao_plus"])
@pytest.mark.parametrize("view", ["perspective", "orthographic"])
def test_ndotv_port_matches_the_specification_on_the_bunny(preset, view):
    """The GLSL port against tests/ports/ndotv_spec.py (a NumPy transcription of the specification that
    shares no code with hbao-ref's estimator), on the bunny with gl_ssao's own noise: measured RMSE
    3.5e-8 to 5.2e-7 (llvmpipe)."""
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "ports"))
    import lineage
    import ndotv_spec

    d, cam, near, far = lineage.bunny_perspective() if view == "perspective" else lineage.bunny_orthographic()
    noise = lineage.noise_from_cos_sin(lineage.snorm16(lineage.gl_ssao_jitters())[1].reshape(4, 4, 4)[::-1], 8)
    p = HBAOParams.preset(preset, radius=0.25, sky_depth=far)
    g = run_glsl_hbao(d, cam, p, noise=noise)
    ref = ndotv_spec.ndotv_ao(d, cam, radius=0.25, sky_depth=far, noise=noise, preset=preset)
    rmse, frac, _ = lineage.compare(g, ref, d)
    assert rmse <= 1e-5 and frac == 0.0, (preset, view, rmse, frac)


@pytest.mark.parametrize("preset", ["gl_ssao", "hbao_plus"])
def test_ndotv_port_stage_dump_matches_reference_stages(preset):
    """With the N.V estimator the shader's stages are the reference's (docs/stages.md): radius_px is the
    march radius R_m, steps its n, wao[k] the undivided weighted sum of direction k."""
    d, cam = terrain(24, 32, seed=5)
    p = HBAOParams.preset(preset, radius=0.8)
    ao, st = run_glsl_hbao(d, cam, p, stages=True)
    _, ref = hbao(d, cam, p, return_stages=True)
    fg = np.isfinite(ref["positions"][..., 2])
    np.testing.assert_allclose(st["radius_px"][fg], ref["radius_px"][fg], rtol=1e-6)
    np.testing.assert_array_equal(st["steps"][fg], ref["steps"][fg])
    np.testing.assert_allclose(st["wao"][fg], ref["wao"][fg], atol=TOL_DECIDED)
    np.testing.assert_allclose(ao, ref["ao"], atol=TOL_DECIDED)
    assert np.ptp(ref["wao"][fg]) > 0.1


@pytest.mark.parametrize("wrong,first", [(None, None), (dict(ndotv_bias=0.0), "wao"),
                                         (dict(march_radius_scale=1.0), "radius_px"),
                                         (dict(march_start="step"), "wao"), ("noise", "rotation")],
                         ids=["right", "no_bias", "radius_scale", "march_start", "noise_transposed"])
def test_compare_names_the_first_departing_stage_of_an_ndotv_port(tmp_path, wrong, first):
    """`hbao-ref compare PORT_STAGES REF_STAGES` names the first stage where an N.V port departs, as for
    horizon ports: the right port passes; a wrong bias departs first in `wao`, a wrong march radius in
    `radius_px`, a transposed noise tile in `rotation` (the reference's sin_t, sin_h and a_max carry no
    horizon and are skipped or missing)."""
    from hbao_ref.comparison_stages import compare_stages
    from hbao_ref.stages_io import write_stages

    d, cam = terrain(48, 64, seed=3)
    p = HBAOParams.preset("gl_ssao_cacheaware", radius=1.6)
    _, ref = hbao(d, cam, p, return_stages=True)
    write_stages(tmp_path / "ref", ref, meta={"params": p.to_dict(), "normals": "reconstructed"})
    noise = None
    port_params = p
    if wrong == "noise":
        noise = np.ascontiguousarray(noise_texture(size=p.noise_size, seed=p.seed).transpose(1, 0, 2))
    elif wrong is not None:
        port_params = p.replace(**wrong)
    _, st = run_glsl_hbao(d, cam, port_params, noise=noise, stages=True)
    write_stages(tmp_path / "port", st)
    rep = compare_stages(tmp_path / "port", tmp_path / "ref")
    assert rep.first_failure == first, (wrong, rep.first_failure, rep.format())
    r = _cli("compare", tmp_path / "port", tmp_path / "ref")
    assert r.returncode == (0 if first is None else 1), r.stdout + r.stderr


# ----------------------------------------------------------------------------- the blur port

#: |blur_glsl - blur_ref64|: the blur is continuous in its inputs (no decisions but the background
#: rule, exact on float32-exact depth), so only float32 rounding of the weights and sums remains:
#: measured max 8.4e-7 (exact 15x15 filter), 2.6e-7 (separable). 5e-6 is a 6x margin.
TOL_BLUR = 5e-6

_BLUR_OPTIONS = [
    dict(),
    dict(separable=False),
    dict(border="skip"),
    dict(range_mode="absolute", sigma_range=0.1),
    dict(sigma_range=math.inf),
    dict(radius_px=3, sigma_spatial=1.7, border="skip", separable=False),
    dict(radius_px=0),
    dict(background_depth=40.0),
    dict(sigma_range=1e-4),
]


def _blur_args(kw):
    """A case of _BLUR_OPTIONS as (BlurParams, keywords of the call): background_depth is not a BlurParams field."""
    kw = dict(kw)
    call = {"background_depth": kw.pop("background_depth")} if "background_depth" in kw else {}
    return BlurParams(**kw), call


def _blur_scene(H=60, W=80):
    d, _ = terrain(H, W, seed=2)
    d[20:24, 30:40] = np.nan
    d[0, :] = 45.0  # background only with background_depth=40
    ao = np.random.default_rng(9).random(d.shape)
    ao[10, 10], ao[11, 11] = 1.5, -0.5  # clipped on input
    return ao, d


@pytest.mark.parametrize("kw", _BLUR_OPTIONS, ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()) or "default")
def test_blur_port_matches_reference(kw):
    ao, d = _blur_scene()
    bp, call = _blur_args(kw)
    ref = cross_bilateral_blur(ao, d, bp, dtype=np.float64, **call)
    g = run_glsl_blur(ao, d, bp, **call)
    assert g.dtype == np.float32 and g.shape == d.shape
    err = np.abs(g.astype(np.float64) - ref)
    assert err.max() <= TOL_BLUR, (kw, err.max())


@pytest.mark.parametrize("wrong", [dict(sigma_range=0.06), dict(separable=False), dict(border="skip"),
                                   dict(sigma_spatial=4.5)])
def test_blur_comparison_detects_wrong_port(wrong):
    ao, d = _blur_scene()
    ref = cross_bilateral_blur(ao, d, dtype=np.float64)
    err = np.abs(run_glsl_blur(ao, d, BlurParams(**wrong)).astype(np.float64) - ref)
    assert np.mean(err > TOL_BLUR) > 0.01, (wrong, np.mean(err > TOL_BLUR))


#: The geometry terms of issue 15 (docs/blur.md), on a terrain with its reconstructed normals.
_GEOMETRY_OPTIONS = [
    dict(normal_power=8.0),
    dict(range_reference="plane"),
    dict(normal_power=32.0, range_reference="plane", separable=False),
    dict(normal_power=2.5, range_reference="plane", border="skip", radius_px=3),
]


@pytest.mark.parametrize("kw", _GEOMETRY_OPTIONS, ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()))
@pytest.mark.parametrize("ortho", [False, True], ids=["persp", "ortho"])
def test_blur_port_geometry_terms_match_reference(kw, ortho):
    from hbao_ref.geometry import reconstruct_normals

    d, cam = terrain(48, 64, seed=4)
    if ortho:
        cam = Camera.orthographic(4.0, 64, 48)
    ao = np.random.default_rng(10).random(d.shape)
    n = reconstruct_normals(d, cam)
    bp = BlurParams(**kw)
    ref = cross_bilateral_blur(ao, d, bp, normals=n, camera=cam, dtype=np.float64)
    g = run_glsl_blur(ao, d, bp, normals=n, camera=cam)
    err = np.abs(g.astype(np.float64) - ref)
    assert err.max() <= TOL_BLUR, (kw, err.max())
    # and the terms matter here: the port without them is far from the reference
    plain = run_glsl_blur(ao, d, BlurParams(**{k: v for k, v in kw.items() if k not in
                                                ("normal_power", "range_reference")}))
    assert np.mean(np.abs(plain - ref) > TOL_BLUR) > 0.01


def test_pipeline_hbao_then_blur():
    """AO then blur, both on the GPU path, against both in NumPy (decided pixels feed the blur)."""
    d, cam = terrain(60, 80, seed=6)
    p = HBAOParams(radius=0.8, directions=8, steps=6)
    from scipy.ndimage import maximum_filter

    rep, a_gl, a_ref = compare("pipeline", d, cam, p)
    _assert_ok(rep)
    b_ref = cross_bilateral_blur(a_ref, d, dtype=np.float64)
    b_gl = run_glsl_blur(a_gl, d)
    # The blur is a weighted mean over a 15x15 window (weights from depth alone), so it cannot
    # amplify AO errors: |error| <= max AO error in the window + the blur's own rounding.
    bound = maximum_filter(rep.err, size=15, mode="nearest") + TOL_BLUR
    assert np.all(np.abs(b_gl - b_ref) <= bound)
    assert np.abs(b_gl - b_ref).max() <= 1e-4


def test_bad_input():
    d, cam = terrain(8, 10)
    with pytest.raises(ValueError):
        run_glsl_hbao(d, cam, "not params")
    with pytest.raises(ValueError):
        run_glsl_hbao(d[:, :5], cam, HBAOParams())
    with pytest.raises(ValueError):
        run_glsl_hbao(d > 0, cam, HBAOParams())
    with pytest.raises(ValueError):
        run_glsl_hbao(d, cam, HBAOParams(), normals=np.zeros((3, 3, 3)))
    with pytest.raises(ValueError):
        run_glsl_blur(np.full((3, 3), np.nan), np.ones((3, 3)))
    with pytest.raises(ValueError):
        run_glsl_blur(np.ones((3, 3)), np.ones((3, 4)))
    with pytest.raises(ValueError):
        run_glsl_blur(np.ones((3, 3)), np.ones((3, 3)), BlurParams(radius_px=-1))


# ----------------------------------------------------------------------------- measurement (docs/glsl_port.md)


def _measure():  # pragma: no cover - run by hand: python tests/test_glsl_port.py
    from hbao_ref.ports.glsl import GLSLHBAO, gl_renderer

    print("renderer:", gl_renderer())
    print("| case | max abs | RMSE | p99.9 | > 1e-4 | max (decided) | undecided |")
    print("|---|---|---|---|---|---|---|")
    pooled, pooled32 = [], []
    worst_flip_margin = np.inf
    for gen in _GROUPS.values():
        errs, errs32, amb = [], [], []
        for name, d, cam, p, normals in gen():
            rep, g, ref = compare(name, d, cam, p, normals=normals)
            ref32 = hbao(d, cam, p, normals=normals, dtype=np.float32)
            e32 = np.abs(ref32.astype(np.float64) - ref)
            pooled.append(rep.err.ravel())
            pooled32.append(e32.ravel())
            if gen is small_cases:
                errs.append(rep.err.ravel())
                errs32.append(e32.ravel())
                amb.append(rep.ambiguous.ravel())
                continue
            print(rep.row())
            print(Report(name + " — *float32 reference*", e32, rep.ambiguous).row())
            bad = rep.err > TOL_DECIDED
            if bad.any():
                mg = decision_margins(d, cam, p, normals=normals)
                worst_flip_margin = float(np.max(mg["snap"][bad])) if worst_flip_margin == np.inf else max(
                    worst_flip_margin, float(np.max(mg["snap"][bad])))
                print(f"<!-- {name}: {bad.sum()} px > TOL, their snap margins {np.sort(mg['snap'][bad])} -->")
        if errs:
            print(Report(f"small random scenes ({len(errs)} cases, pooled)", np.concatenate(errs),
                         np.concatenate(amb)).row())
            print(Report("small — *float32 reference*", np.concatenate(errs32), np.concatenate(amb)).row())
    e, e32 = np.concatenate(pooled), np.concatenate(pooled32)
    print(f"pooled port: n={e.size} max {e.max():.2e} p99.9 {np.quantile(e, .999):.2e} >1e-4 {np.mean(e > 1e-4):.3%}")
    print(f"pooled f32 reference: max {e32.max():.2e} p99.9 {np.quantile(e32, .999):.2e} >1e-4 {np.mean(e32 > 1e-4):.3%}")
    print("largest snap margin among pixels beyond TOL_DECIDED:", worst_flip_margin)
    # Runtime, 320x240.
    d, cam = terrain(240, 320)
    p = HBAOParams(radius=0.8, directions=8, steps=6)
    port = GLSLHBAO()
    port.run(d, cam, p)
    t = time.perf_counter()
    for _ in range(5):
        port.run(d, cam, p)
    tg = (time.perf_counter() - t) / 5
    t = time.perf_counter()
    hbao(d, cam, p)
    tr = time.perf_counter() - t
    print(f"320x240, N=8, steps=6: GLSL {tg * 1e3:.1f} ms/frame (upload+dispatch+readback), NumPy float64 {tr * 1e3:.0f} ms")
    print("| blur options | max abs | RMSE |")
    print("|---|---|---|")
    ao, d = _blur_scene(120, 160)
    for kw in _BLUR_OPTIONS:
        bp, call = _blur_args(kw)
        e = np.abs(run_glsl_blur(ao, d, bp, **call) - cross_bilateral_blur(ao, d, bp, dtype=np.float64, **call))
        print(f"| {kw or 'default (r=7, separable, relative 0.05, nearest)'} | {e.max():.1e} | {np.sqrt(np.mean(e * e)):.1e} |")
    ao, d = np.random.default_rng(0).random((240, 320)), terrain(240, 320)[0]
    for sep in (True, False):
        run_glsl_blur(ao, d, BlurParams(separable=sep))
        t = time.perf_counter()
        run_glsl_blur(ao, d, BlurParams(separable=sep))
        tg = time.perf_counter() - t
        t = time.perf_counter()
        cross_bilateral_blur(ao, d, params=BlurParams(separable=sep))
        tr = time.perf_counter() - t
        print(f"blur 320x240 r=7 separable={sep}: GLSL {tg * 1e3:.1f} ms, NumPy {tr * 1e3:.0f} ms")
    # Input quantisation: float64 depth that is not float32-exact, compared with the reference on it.
    d64, cam = terrain(seed=0)
    d64 = d64 + 1e-4 * np.sin(np.arange(d64.size).reshape(d64.shape))
    p = HBAOParams(radius=0.8, directions=8, steps=6)
    ref = hbao(d64, cam, p)
    g = run_glsl_hbao(d64, cam, p)
    amb = ambiguous_mask(decision_margins(d64, cam, p))
    print(Report("terrain, float64 depth (not float32-exact) uploaded as R32F", np.abs(g - ref), amb).row())


if __name__ == "__main__":  # pragma: no cover
    _measure()
