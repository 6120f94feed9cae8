"""Tile size against the number of worker threads (docs/performance.md, "Tiles and threads").

1600x1200, 6x6, float32, AO only; three interleaved rounds, median wall time.
Run: python bench/tiles_threads.py
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "src"))
import numpy as np, time, hbao_ref as H, os
from hbao_ref import tiles as E
from hbao_ref.synthetic import sphere_scene
d, cam, n = sphere_scene(1600, 1200)
p = H.HBAOParams(radius=0.5)
H.hbao(d, cam, p, normals=n, dtype=np.float32)
res = {}
for rnd in range(3):
    for tile in [8192, 16384, 32768, 65536, 131072, 262144]:
        for w in [1, 2]:
            E.TILE = tile
            t = time.perf_counter(); H.hbao(d, cam, p, normals=n, dtype=np.float32, workers=w); el = time.perf_counter() - t
            res.setdefault((tile, w), []).append(el)
for k, v in sorted(res.items()):
    print(k, 'median', round(float(np.median(v)), 3), [round(x, 3) for x in v])
print('load', os.getloadavg())
