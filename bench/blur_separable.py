"""How far the seed's separable (X then Y) cross bilateral blur is from the exact 2-D filter.

Measured on the bundled scenes (raw AO of hbao(radius=0.25), seed-default
15x15 blur), at full resolution and for the half-resolution upsampling blur;
max and RMS difference over foreground pixels, and the same restricted to
pixels within 3 px of a depth edge. Run: python bench/blur_separable.py
The output is quoted in docs/algorithm.md ("Blur").
"""

import sys
from pathlib import Path

import numpy as np
from scipy import ndimage

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "src"))
import hbao_ref  # noqa: E402
from hbao_ref import BlurParams, HBAOParams  # noqa: E402
from hbao_ref.scenes import load_scene  # noqa: E402


def edge_band(depth, width=3, rel=0.05):
    d = np.where(np.isfinite(depth), depth, 1e30)
    gy, gx = np.abs(np.diff(d, axis=0, append=d[-1:])), np.abs(np.diff(d, axis=1, append=d[:, -1:]))
    edge = (gx > rel * d) | (gy > rel * d)
    return ndimage.binary_dilation(edge, iterations=width)


def main():
    p = HBAOParams(radius=0.25)
    print("| scene | path | max | RMS | max near depth edges | RMS near depth edges |")
    print("|---|---|---|---|---|---|")
    for scene in ("bunny", "dragon", "armadillo", "blender"):
        depth, cam, normals = load_scene(scene)
        fg = np.isfinite(depth) & (depth > 0)
        band = edge_band(depth) & fg
        raw = hbao_ref.hbao(depth, cam, p, normals=normals)
        sep = hbao_ref.cross_bilateral_blur(raw, depth, params=BlurParams())
        ex = hbao_ref.cross_bilateral_blur(raw, depth, params=BlurParams(separable=False))
        dh, nh = hbao_ref.downsample_depth(depth, normals=normals)
        raw_h = hbao_ref.hbao(dh, hbao_ref.half_camera(cam), p, normals=nh)
        usep = hbao_ref.bilateral_upsample_blur(raw_h, dh, depth, params=BlurParams())
        uex = hbao_ref.bilateral_upsample_blur(raw_h, dh, depth, params=BlurParams(separable=False))
        for name, a, b in (("full resolution", sep, ex), ("half-res upsampling", usep, uex)):
            e = np.abs(a - b)
            print(f"| {scene} | {name} | {e[fg].max():.2e} | {np.sqrt(np.mean(e[fg] ** 2)):.2e} | "
                  f"{e[band].max():.2e} | {np.sqrt(np.mean(e[band] ** 2)):.2e} |")


if __name__ == "__main__":
    main()
