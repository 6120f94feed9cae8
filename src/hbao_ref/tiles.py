"""How an image is cut into tiles of pixels and the tiles are run (the vectorisation, not an algorithm step).

:func:`hbao_ref.hbao` and :func:`hbao_ref.converged_hbao` evaluate pixels
tile by tile: :func:`tile_plan` cuts the image (or a list of pixels) into
tiles of about :func:`tile_pixels` pixels, :func:`tile_positions` gives a
tile's pixels, :func:`descending` sorts them by step count so that the pixels
still marching at step ``j`` are a prefix of the tile, and :func:`run_tiles`
runs the tiles in threads or forked worker processes
(:mod:`hbao_ref.parallel`). The result does not depend on the tiles, bit for
bit (``tests/test_estimator.py``, ``tests/test_parallel.py``). Sizes are
measured in docs/performance.md ("Tiles and threads"). Conventions:
docs/conventions.md.
"""

from __future__ import annotations

import numpy as np

from .parallel import run_parallel, run_processes

__all__ = ["TILE", "TILE_BYTES", "TILE_BYTES_PROCESSES", "BLOCK_W", "tile_pixels", "tile_plan", "tile_positions",
           "descending", "check_pixels", "progress_bar", "run_tiles"]

#: Bytes of one working array of a tile: 256 KiB (65536 float32 or 32768 float64 pixels). Smaller
#: tiles fit the cache better with one thread, but with two they spend more of their time holding
#: the GIL between NumPy calls; measured in docs/performance.md ("Tiles and threads").
TILE_BYTES = 1 << 18
#: The same in worker processes (parallel.run_processes), where nothing contends for the GIL: 128 KiB
#: was measured and not kept (6-8 % more CPU than 256 KiB, one worker, paired; docs/performance.md).
TILE_BYTES_PROCESSES = 1 << 18
#: Pixels of a tile when set (None: from the byte sizes above); tests set it to force many tiles.
TILE = None
#: About the width in pixels of the image blocks that tiles are cut from (see tile_plan).
BLOCK_W = 256


def tile_pixels(dt, *, processes: bool = False) -> int:
    """Pixels of one tile in the working dtype ``dt``: :data:`TILE` when set, else :data:`TILE_BYTES`
    (:data:`TILE_BYTES_PROCESSES` in worker processes) of them."""
    return TILE if TILE is not None else (TILE_BYTES_PROCESSES if processes else TILE_BYTES) // np.dtype(dt).itemsize


def tile_plan(shape, sel, tile: int, *, workers: int = 1):
    """The tiles of one call: ``(start, stop)`` ranges of ``sel`` or, for the whole image, blocks.

    The image is cut into a grid of blocks of at most about ``tile`` pixels: as few as that
    allows, rounded up to a multiple of ``workers`` (so that no thread idles at the end), and about
    ``BLOCK_W`` pixels wide (so that a block's samples stay near it in the depth buffer). Every
    stage of a tile (step counts, compaction, the sort, the march) runs inside the tile, in the
    worker threads, on tile-sized arrays: no pass over the whole image is left but
    :func:`hbao_ref.prepare.prepare`'s (docs/performance.md, "Image size").
    """
    if sel is not None:
        return [(start, min(start + tile, sel.size)) for start in range(0, sel.size, tile)]
    H, W = shape
    count = -(-H * W // tile)
    count = -(-count // workers) * workers
    # Columns of blocks at most BLOCK_W wide (never more than W, nor than the tile count).
    wide = min(-(-W // min(BLOCK_W, W)), count)
    # Columns: the largest divisor of the tile count up to `wide` (every block then has the same
    # size), unless that is under half of `wide` (a prime count): then `wide`, with more rows.
    nbc = max(c for c in range(1, wide + 1) if count % c == 0)
    if 2 * nbc < wide:
        nbc = wide
    nbr = min(H, -(-count // nbc))
    bw, bh = -(-W // nbc), -(-H // nbr)
    return [(r0, min(r0 + bh, H), c0, min(c0 + bw, W)) for r0 in range(0, H, bh) for c0 in range(0, W, bw)]


def tile_positions(plan_item, width, sel):
    """Positions (into ``sel``, or flat pixel indices) and flat pixel indices of one tile."""
    if sel is not None:
        start, stop = plan_item
        pos = np.arange(start, stop)
        return pos, sel[pos]
    r0, r1, c0, c1 = plan_item
    pos = (np.arange(r0, r1)[:, None] * width + np.arange(c0, c1)).reshape(-1)
    return pos, pos


def descending(key, bound):
    """The stable order of ``key`` descending (``0 <= key <= bound``).

    Small integer keys are sorted as int16, for which NumPy's stable sort is a radix sort
    (O(n); docs/performance.md).
    """
    if np.issubdtype(key.dtype, np.integer) and bound < 2**15:
        return np.argsort(-key.astype(np.int16), kind="stable")
    return np.argsort(-key, kind="stable")


def check_pixels(pixels, shape) -> np.ndarray:
    """Flat indices of a ``(K, 2)`` array of ``(row, col)`` (validated)."""
    H, W = shape
    pix = np.asarray(pixels)
    if pix.ndim != 2 or pix.shape[1] != 2 or not np.issubdtype(pix.dtype, np.integer):
        raise ValueError(f"pixels must be a (K, 2) integer array of (row, col), got shape {pix.shape}")
    if np.any(pix[:, 0] < 0) or np.any(pix[:, 0] >= H) or np.any(pix[:, 1] < 0) or np.any(pix[:, 1] >= W):
        raise ValueError("pixels has a (row, col) outside the image")
    return (pix[:, 0] * W + pix[:, 1]).astype(np.int64)


def progress_bar(progress, total, desc, *, unit="tile"):
    """A tqdm bar when ``progress`` is true and standard error is a terminal (or ``progress="always"``)."""
    if not progress:
        return None
    import sys

    if progress != "always" and not sys.stderr.isatty():
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit=unit, leave=False)


def run_tiles(fn, tiles, workers, *, progress=False, processes=False):
    """Run ``fn`` over independent tiles in threads or worker processes (:mod:`hbao_ref.parallel`), with a progress bar."""
    bar = progress_bar(progress, len(tiles), "hbao")
    run = run_processes if processes and len(tiles) > 1 else run_parallel
    try:
        run(fn, tiles, workers, on_done=None if bar is None else (lambda: bar.update(1)))
    finally:
        if bar is not None:
            bar.close()
