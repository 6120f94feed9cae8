#!/usr/bin/env python
"""A contact sheet of a frame sequence's PNG previews (docs/batch.md), with the project venv.

    .venv/bin/python scripts/contact_sheet.py 'out/ao.####.png' 1-8 docs/batch_contact_sheet.png [--cols 4] [--scale 2]

Frames go left to right, top to bottom, each downsampled by ``--scale`` (mean of scale x scale blocks),
with a 2-pixel white gutter. 8-bit grey or RGB in, 8-bit out (the preview's values, no transfer curve).
"""

from __future__ import annotations

import argparse

import imageio.v3 as iio
import numpy as np

from hbao_ref.batch import frame_path, parse_frames


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pattern")
    ap.add_argument("frames")
    ap.add_argument("out")
    ap.add_argument("--cols", type=int, default=4)
    ap.add_argument("--scale", type=int, default=2)
    a = ap.parse_args(argv)
    imgs = [np.asarray(iio.imread(frame_path(a.pattern, f), plugin="pillow"), dtype=np.float64)
            for f in parse_frames(a.frames)]
    s = a.scale
    small = []
    for im in imgs:
        h, w = (im.shape[0] // s) * s, (im.shape[1] // s) * s
        im = im[:h, :w]
        small.append(im.reshape(h // s, s, w // s, s, *im.shape[2:]).mean(axis=(1, 3)))
    h, w = small[0].shape[:2]
    rows = -(-len(small) // a.cols)
    g = 2
    sheet = np.full((rows * h + (rows + 1) * g, a.cols * w + (a.cols + 1) * g, *small[0].shape[2:]), 255.0)
    for i, im in enumerate(small):
        r, c = divmod(i, a.cols)
        sheet[g + r * (h + g): g + r * (h + g) + h, g + c * (w + g): g + c * (w + g) + w] = im
    iio.imwrite(a.out, np.clip(np.rint(sheet), 0, 255).astype(np.uint8), plugin="pillow", extension=".png")


if __name__ == "__main__":
    main()
