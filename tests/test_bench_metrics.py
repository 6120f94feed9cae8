"""The benchmarks' own math (bench/common.py): the bias/noise split, the FLIP wrapper, the Pareto front,
and what the scripts built on them (bench/seed_scale.py, bench/low_bias.py) make of them.

No benchmark runs here: synthetic images with a known bias and noise (closed forms), and small images
for FLIP (NVIDIA's ``flip_evaluator``, the ``bench`` extra).
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


def _bench(name):
    """Import ``bench/<name>.py``."""
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(ROOT / "bench"))


@pytest.fixture(scope="module")
def common():
    return _bench("common")


# ---------------------------------------------------------------- bias / noise


def test_bias_variance_by_hand(common):
    # one pixel, two seeds: X = T + 1, T + 3.  M = T + 2, s^2 = (1 + 1) / 1 = 2, MSE = (1 + 9) / 2 = 5,
    # (M - T)^2 = 4 = b^2 + s^2 / K  ->  b^2 = 4 - 2 / 2 = 3, and 3 + 2 = 5.
    T = np.array([[0.25]])
    s = common.bias_variance([T + 1, T + 3], T, np.ones((1, 1), bool))
    assert s["k"] == 2
    assert s["mse"] == pytest.approx(5.0)
    assert s["var"] == pytest.approx(2.0)
    assert s["bias2"] == pytest.approx(3.0)
    assert s["rmse_of_mean"] == pytest.approx(2.0)
    assert s["bias"] == pytest.approx(np.sqrt(3.0))


@pytest.mark.parametrize("K", [2, 4, 8])
def test_bias_variance_recovers_known_bias_and_noise(common, K):
    """X_k = T + b(p) + sigma z_k: the split must return mean b^2 and sigma^2 (unbiased, finite-K corrected)."""
    rng = np.random.default_rng(K)
    H, W = 100, 200
    T = rng.uniform(0.3, 0.9, (H, W))
    jj = np.arange(W)[None, :]
    b = 0.03 * np.sin(jj / 7.0) * np.ones((H, 1))  # a structured bias, mean b^2 = 0.03^2 / 2
    sigma = 0.05
    mask = np.ones((H, W), bool)
    mask[:10] = False
    X = [T + b + sigma * rng.standard_normal((H, W)) for _ in range(K)]
    X[0][~mask] = 99.0  # outside the mask: must not count
    s = common.bias_variance(X, T, mask)
    n = int(mask.sum())
    b2_true = float(np.mean(b[mask] ** 2))
    # standard errors of the estimators for Gaussian noise: var_hat ~ sigma^2 chi2_{n(K-1)} / (n(K-1))
    se_var = sigma ** 2 * np.sqrt(2.0 / (n * (K - 1)))
    assert abs(s["var"] - sigma ** 2) < 5 * se_var
    # bias2_hat = mean (b + e)^2 - var_hat / K with e ~ N(0, sigma^2 / K): sd about 2 sqrt(b2 sigma^2 / (K n))
    se_b2 = 2 * np.sqrt(b2_true * sigma ** 2 / (K * n)) + np.sqrt(2.0 / n) * sigma ** 2 / K
    assert abs(s["bias2"] - b2_true) < 5 * se_b2
    assert s["mse"] == pytest.approx(s["bias2"] + s["var"], rel=1e-12)
    # the uncorrected error of the mean image over-estimates the bias by the noise left in a K-image mean
    assert s["rmse_of_mean"] ** 2 == pytest.approx(b2_true + sigma ** 2 / K, rel=0.05)


def test_bias_variance_pure_noise_has_no_bias(common):
    rng = np.random.default_rng(1)
    T = np.full((64, 64), 0.5)
    X = [T + 0.1 * rng.standard_normal(T.shape) for _ in range(4)]
    s = common.bias_variance(X, T, np.ones(T.shape, bool))
    assert abs(s["bias2"]) < 5 * 0.1 ** 2 * np.sqrt(2.0 / T.size)
    assert s["noise"] == pytest.approx(0.1, rel=0.05)
    # pure bias, no noise: everything is bias
    s = common.bias_variance([T + 0.02] * 3, T, np.ones(T.shape, bool))
    assert s["var"] == 0.0 and s["bias"] == pytest.approx(0.02)


def test_bias_variance_needs_two_images(common):
    with pytest.raises(ValueError, match="at least 2"):
        common.bias_variance([np.zeros((2, 2))], np.zeros((2, 2)), np.ones((2, 2), bool))


# ---------------------------------------------------------------- FLIP


def _scene(v, shape=(64, 96)):
    a = np.full(shape, 0.6)
    a[20:44, 30:70] = v  # a patch on a grey wall
    return a


def test_flip_of_identical_images_is_zero(common):
    a = _scene(0.3)
    m = common.flip_error_map(a, a)
    assert m.shape == a.shape
    assert float(np.abs(m).max()) == 0.0


def test_flip_orders_darker_and_brighter_as_flip_itself_does(common):
    import flip_evaluator

    ref = _scene(0.6)  # uniform 0.6
    fg = np.ones(ref.shape, bool)
    errs = {}
    for v in (0.55, 0.4, 0.1, 0.9):
        errs[v] = common.flip_metrics(_scene(v), ref, fg, prefix="x")["x_flip"]
        # the wrapper's whole-image mean is FLIP's own mean of the grey image written as RGB
        rgb = lambda a: np.repeat(a[..., None], 3, axis=-1).astype(np.float32)  # noqa: E731
        _, own, params = flip_evaluator.evaluate(rgb(ref), rgb(_scene(v)), "LDR")
        assert params["ppd"] == pytest.approx(common.FLIP_PPD, abs=0.05)
        assert common.flip_metrics(_scene(v), ref, fg, prefix="x")["x_flip_all"] == pytest.approx(own, rel=1e-5)
    assert 0 < errs[0.55] < errs[0.4] < errs[0.1]  # darker and darker is seen as more different
    assert errs[0.9] > errs[0.55]


def test_flip_foreground_mean_uses_the_mask(common):
    ref = _scene(0.6)
    test = _scene(0.2)
    fg = np.zeros(ref.shape, bool)
    fg[20:44, 30:70] = True
    m = common.flip_metrics(test, ref, fg, prefix="x")
    assert m["x_flip"] > m["x_flip_all"] > 0  # the difference is inside the mask; the rest dilutes the mean
    far = np.zeros(ref.shape, bool)
    far[:4, :4] = True  # far from the patch (beyond FLIP's filters at 67 ppd)
    assert common.flip_metrics(test, ref, far, prefix="x")["x_flip"] < 1e-3


def test_ao_to_flip_ldr_is_grey_rgb_clipped(common):
    x = common.ao_to_flip_ldr(np.array([[-0.5, 0.25, 1.5]]))
    assert x.shape == (1, 3, 3) and x.dtype == np.float32
    assert np.array_equal(x[0], np.array([[0, 0, 0], [0.25, 0.25, 0.25], [1, 1, 1]], np.float32))


# ---------------------------------------------------------------- Pareto front


def test_pareto_front(common):
    pts = [(10, 0.5), (20, 0.3), (15, 0.6), (30, 0.3), (5, 0.9), (40, 0.1), (20, 0.2)]
    # (15, 0.6) is beaten by (10, 0.5); (20, 0.3) and (30, 0.3) by (20, 0.2)
    assert common.pareto(pts) == [4, 0, 6, 5]
    pts = [(1.0, 0.5), (0.5, 1.0), (1.0, 1.0), (2.0, 0.4), (2.0, 0.6), (0.5, 1.2), (3.0, 0.4)]
    # (1, 1) is beaten by (1, 0.5); (2, 0.6) by (2, 0.4); (0.5, 1.2) by (0.5, 1); (3, 0.4) by (2, 0.4)
    assert common.pareto(pts) == [1, 0, 3]


# ---------------------------------------------------------------- round-robin timing


def test_round_robin_runs_repeat_by_repeat_and_keeps_the_first_outputs(common):
    calls, firsts, repeats_done = [], [], []

    def run(g):
        calls.append(g)
        return np.full(2, len(g)), np.arange(3) * len(g)  # the same every time

    times, first, loads = common.round_robin(["a", "bb"], run, 3, differ=lambda g: f"{g} differs",
                                             on_first=lambda g, out: firsts.append((g, out[0][0])),
                                             after_repeat=repeats_done.append)
    assert calls == ["a", "bb"] * 3  # repeat 1 of every group, then repeat 2, ...
    assert firsts == [("a", 1), ("bb", 2)] and repeats_done == [0, 1, 2]
    assert np.array_equal(first["bb"][1], [0, 2, 4])
    for g in ("a", "bb"):
        assert len(times[g]) == 3 and all(s.wall >= 0 and s.cpu >= 0 for s in times[g])
        assert len(loads[g]) == 6 and all(x >= 0 for x in loads[g])  # before and after every run


def test_round_robin_refuses_a_run_that_differs_from_the_first(common):
    n = {"k": 0}

    def run(g):
        n["k"] += 1
        return np.zeros(2), np.full(2, 0.0 if n["k"] < 4 else 1e-300)  # the 4th run: "b", repeat 2

    with pytest.raises(AssertionError, match="^b differs$"):
        common.round_robin(["a", "b"], run, 3, differ=lambda g: f"{g} differs")
    assert n["k"] == 4


# ---------------------------------------------------------------- the scripts on top


def test_low_bias_metrics_are_the_split_under_its_names():
    """bench/low_bias.py's columns on K runs = truth + offset c + noise e_k, the noise summing to 0 over k
    at every pixel: the mean over seeds is truth + c exactly, so bias = |c| and the signed mean c; the
    variance is known; MSE = c^2 + mean e^2 (the cross term vanishes)."""
    low_bias = _bench("low_bias")
    rng = np.random.default_rng(1)
    truth = rng.random(500)
    e = rng.standard_normal((4, 500))
    e -= e.mean(0)  # zero mean over the seeds at every pixel
    runs = truth + 0.02 + 0.01 * e
    m = low_bias.metrics(runs, truth, np.ones(500, bool))
    assert m["bias"] == pytest.approx(0.02, rel=1e-9)
    assert m["signed_mean"] == pytest.approx(0.02, rel=1e-9)
    var = np.mean((0.01 * e).var(0, ddof=1))
    assert m["std"] == pytest.approx(np.sqrt(var), rel=1e-9)
    assert m["bias_corr"] == pytest.approx(np.sqrt(0.02**2 - var / 4), rel=1e-9)
    assert m["rmse"] == pytest.approx(np.sqrt(0.02**2 + np.mean((0.01 * e) ** 2)), rel=1e-9)
    # the mask selects the pixels (here: those of the first half, shifted by -c elsewhere)
    runs[:, 250:] -= 0.04
    half = np.arange(500) < 250
    assert low_bias.metrics(runs, truth, half)["signed_mean"] == pytest.approx(0.02, rel=1e-9)


def test_seed_scale_targets_pick_the_blur_that_wins_on_both_metrics_everywhere():
    seed_scale = _bench("seed_scale")

    def row(scene, res, blur, t, rmse, flip, ds=(6, 6)):
        return {"scene": scene, "directions": ds[0], "steps": ds[1], "resolution": res, "blur": blur,
                "wall_ms": t, "conv_rmse": rmse, "conv_flip": flip, "rt_rmse": rmse, "rt_flip": None}

    rows = []
    for sc, k in (("a", 1.0), ("b", 1.1)):
        rows += [row(sc, "full", "off", 100, 0.020 * k, 0.030 * k),
                 row(sc, "full", "A", 110, 0.018 * k, 0.029 * k),  # better in both on both scenes
                 row(sc, "full", "B", 120, 0.017 * k, 0.028 * k if sc == "a" else 0.040),  # worse FLIP on b
                 row(sc, "full", "C", 105, 0.019 * k, 0.0295 * k),  # better in both, higher FLIP than A
                 row(sc, "half", "off", 30, 0.025 * k, 0.035 * k),
                 row(sc, "half", "A", 40, 0.026 * k, 0.034 * k)]  # RMSE worse: no winner at half
    t = seed_scale.targets(rows, ["a", "b"])
    assert t["by_resolution"]["full"]["best_winner"] == "A"
    wins = {c["blur"]: c["wins_both"] for c in t["by_resolution"]["full"]["compared"]}
    assert wins == {"A": True, "B": False, "C": True}
    assert t["by_resolution"]["half"]["best_winner"] is None
    # time-FLIP front (worst scene): half off (60 ms), half A (80), full off? no: full C (210) ... full A (220)
    front = [tuple(c) for c in t["flip_front_half"]]
    assert front == [(6, 6, "half", "off"), (6, 6, "half", "A")]
    assert (6, 6, "full", "A") in [tuple(c) for c in t["flip_front_blurred"]]
