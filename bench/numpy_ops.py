"""Cost of the NumPy operations the estimator's inner loop is made of (docs/performance.md).

One tile of 65,536 float32 values; gathers with indices spread like a march's
(local, with a stride of 15 pixels). Median-free: the best of 3 repeats of
200 calls, in microseconds per call. Run: python bench/numpy_ops.py
"""

import timeit

import numpy as np

n = 65536
HW = 1600 * 1200
rng = np.random.default_rng(0)
buf = rng.random(HW).astype(np.float32)
s32 = (np.arange(n) * 15 + 10000 + rng.integers(-3000, 3000, n)).astype(np.int32)
a = rng.random(n).astype(np.float32)
b = a.copy()
ok = a > 0.3


def t(f, k=200):
    return min(timeit.repeat(f, number=k, repeat=3)) / k * 1e6


rows = [
    ("np.take(buf, int32 idx)", lambda: np.take(buf, s32)),
    ("np.take(buf, int64 idx)", lambda: np.take(buf, s32.astype(np.int64))),
    ("buf[idx] (fancy indexing)", lambda: buf[s32]),
    ("a * a", lambda: a * a),
    ("a - a", lambda: a - a),
    ("a / a", lambda: a / a),
    ("np.sqrt(a)", lambda: np.sqrt(a)),
    ("np.floor(a)", lambda: np.floor(a)),
    ("np.clip(a, 0, 5)", lambda: np.clip(a, 0, 5)),
    ("np.maximum(a, tiny)", lambda: np.maximum(a, np.float32(1e-30))),
    ("np.fmax(a, 0, out=b)", lambda: np.fmax(a, 0, out=b)),
    ("a < 1", lambda: a < 1),
    ("ok & ok", lambda: ok & ok),
    ("a * ok (mask by multiply)", lambda: a * ok),
    ("np.where(ok, a, nan)", lambda: np.where(ok, a, np.float32(np.nan))),
    ("np.copyto(b, nan, where=~ok)", lambda: np.copyto(b, np.nan, where=~ok)),
    ("a.astype(int32)", lambda: a.astype(np.int32)),
]
print(f"numpy {np.__version__}; {n} float32 values per call")
print("| operation | us per call |")
print("|---|---|")
for name, f in rows:
    print(f"| `{name}` | {t(f):.1f} |")
