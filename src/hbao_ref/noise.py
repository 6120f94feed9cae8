"""The per-pixel randomisation: a tiled, seeded noise texture (seed: "per-pixel randomisation").

The seed rotates the set of directions randomly per pixel and jitters the
samples by a random fraction of a step. NVIDIA's SDK reads both from a tiled
64x64 texture (``tRandom.Load(pos & 63)``); HBAO+ and the scanberg port use a
4x4 tile. hbao-ref defaults to a 4x4 tile because a 15x15 blur (the seed's
example) then averages each of the 16 rotations almost evenly, so the blur
removes the noise instead of leaving structured residue; any size can be
asked for.

Layout (``docs/conventions.md``, "Noise texture"): ``(size, size, 2)`` float64,
pixel ``(i, j)`` reads texel ``(i % size, j % size)``; channel 0 is the
rotation fraction ``u`` (direction ``k`` of ``N`` is at angle
``2 pi (k + u) / N``), channel 1 the jitter ``s`` (sample ``j`` at distance
``(j + 1 + s) * step``). Values are stratified: over the ``size**2`` texels
both channels take one value in each interval ``[m, m+1) / size**2`` (a
random permutation, a random offset inside the stratum), rounded down to a
multiple of ``2**-16`` so that float32 (and any GPU texture of 32-bit floats)
holds them exactly.
"""

from __future__ import annotations

import numpy as np

from ._compat import keyword_only_options
from ._errstate import own_errstate

__all__ = ["noise_texture", "tile_noise", "noise_from_cos_sin", "check_noise", "resolve_noise"]

_QUANT = 2.0**16


@own_errstate
@keyword_only_options
def noise_texture(*, size: int = 4, seed: int = 0) -> np.ndarray:
    """The deterministic noise texture hbao-ref uses for ``noise="texture"``.

    Parameters
    ----------
    size : int
        Side of the square tile (>= 1).
    seed : int
        Seed (>= 0) of NumPy's PCG64 generator.

    Returns
    -------
    ndarray, shape (size, size, 2), float64
        ``[..., 0]`` rotation fraction in ``[0, 1)``, ``[..., 1]`` jitter in
        ``[0, 1)``; multiples of ``2**-16``. Layout: ``docs/conventions.md``.

    Examples
    --------
    >>> from hbao_ref import noise_texture
    >>> t = noise_texture(size=4, seed=0)
    >>> t.shape, float(t.min()) >= 0.0, float(t.max()) < 1.0
    ((4, 4, 2), True, True)
    >>> sorted((t[..., 0] * 16).astype(int).ravel().tolist()) == list(range(16))   # one rotation per stratum
    True
    """
    from ._validate import integer
    from .params import MAX_NOISE_SIZE, MAX_SEED

    size = integer("size", size, hi=MAX_NOISE_SIZE)
    seed = integer("seed", seed, lo=0, hi=MAX_SEED)
    rng = np.random.Generator(np.random.PCG64(seed))
    n = size * size
    out = np.empty((n, 2))
    for c in range(2):
        strata = rng.permutation(n)
        u = (strata + rng.random(n)) / n
        out[:, c] = np.floor(u * _QUANT) / _QUANT
    return out.reshape(size, size, 2)


@own_errstate
def tile_noise(noise: np.ndarray, rows: np.ndarray, cols: np.ndarray):
    """Rotation fraction and jitter read by pixels ``(rows, cols)`` from a tiled texture."""
    th, tw = noise.shape[:2]
    # One gather of whole texels by flat index (10x faster than indexing with a row and a column
    # array for 65536 pixels, bench/setup_parts.py); & for a power-of-two size is % exactly.
    r = rows & (th - 1) if th & (th - 1) == 0 else rows % th
    c = cols & (tw - 1) if tw & (tw - 1) == 0 else cols % tw
    texel = np.take(noise.reshape(th * tw, 2), r * tw + c, axis=0)
    return texel[..., 0], texel[..., 1]


@own_errstate
def check_noise(noise, *, name: str = "noise") -> np.ndarray:
    """Validate a caller-supplied noise array: ``(h, w, 2)``, finite, values in ``[0, 1)``."""
    from ._validate import is_real_dtype

    a = np.asarray(noise)
    if not is_real_dtype(a.dtype):
        raise ValueError(f"{name} must be a real (h, w, 2) array, got dtype {a.dtype}")
    if a.ndim != 3 or a.shape[2] != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{name} must have shape (h, w, 2), got {a.shape}")
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)) or np.any(a < 0) or np.any(a >= 1):
        raise ValueError(f"{name} values must be finite and in [0, 1)")
    return a


def noise_from_cos_sin(baked, directions: int, *, quantize: bool = False) -> np.ndarray:
    """Recover hbao-ref's noise layout from a port's baked ``(cos a, sin a, jitter)`` texture.

    NVIDIA's SDK reads ``tRandom.Load(pos & 63) = (cos a, sin a, jitter)`` and rotates its table of
    ``N`` directions by ``a``, so direction ``k`` lies at ``a + 2 pi k / N`` (the host usually picks
    ``a = 2 pi rand / N``: docs/porting.md). hbao-ref puts direction ``k`` at ``2 pi (k + u) / N``, so
    ``u = N atan2(sin a, cos a) / (2 pi)`` taken modulo 1; the jitter is the same number.

    Parameters
    ----------
    baked : (h, w, 3) or (h, w, 4) array_like
        The texture as the port uploads it, row 0 at the top (flip a GL texture whose row 0 is the
        bottom first), channels ``cos a``, ``sin a``, ``jitter`` (a fourth is ignored).
    directions : int
        ``N``, the port's number of directions.
    quantize : bool
        Round ``u`` and the jitter to the nearest multiple of ``2**-16`` (the grid of
        :func:`noise_texture`): exact recovery of a texture baked from hbao-ref's own noise in float32.

    Returns
    -------
    ndarray, shape (h, w, 2), float64
        ``[..., 0]`` rotation fraction ``u``, ``[..., 1]`` jitter ``s``, both in ``[0, 1)``: the layout
        the ``noise=`` argument of :func:`hbao_ref.hbao` takes (docs/conventions.md). When ``a`` spans
        the whole circle (``a = 2 pi rand``), ``u`` still gives the same set of directions; only the
        direction index ``k`` of the per-direction stages is shifted by ``floor(N a / 2 pi)``.
    """
    from ._validate import integer

    n = integer("directions", directions)
    b = np.asarray(baked, dtype=np.float64)
    if b.ndim != 3 or b.shape[2] not in (3, 4) or 0 in b.shape:
        raise ValueError(f"baked must have shape (h, w, 3) or (h, w, 4), got {b.shape}")
    if not np.all(np.isfinite(b[..., :3])):
        raise ValueError("baked values must be finite")
    u = np.mod(np.arctan2(b[..., 1], b[..., 0]) * (n / (2 * np.pi)), 1.0)
    s = b[..., 2].copy()
    if quantize:
        u = np.rint(u * _QUANT) / _QUANT
        s = np.rint(s * _QUANT) / _QUANT
    u = np.where(u >= 1.0, 0.0, u)  # -0 rounding below a whole turn is the same direction set
    return check_noise(np.stack([u, s], axis=-1), name="recovered noise")


def resolve_noise(params, noise) -> np.ndarray | None:
    """Step 4's noise tile for a call: the caller's ``noise`` (checked), else ``params``'s texture, or None
    for ``params.noise == "none"`` (rotation and jitter 0)."""
    if noise is not None:
        return check_noise(noise)
    if params.noise == "none":
        return None
    return noise_texture(size=params.noise_size, seed=params.seed)
