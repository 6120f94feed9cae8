"""hbao-ref: the reference implementation of horizon-based ambient occlusion (HBAO).

Conventions (frames, pixel centres, depth and normal encodings, what 0 and 1
mean) are defined once in ``docs/conventions.md``; which slide or source each
step follows is in ``docs/algorithm.md``.
"""

from .camera import Camera
from .estimator import converged_hbao, hbao
from .geometry import reconstruct_normals
from .noise import noise_texture
from .params import BlurParams, HBAOParams

__all__ = ["Camera", "HBAOParams", "BlurParams", "hbao", "converged_hbao", "noise_texture", "reconstruct_normals"]
__version__ = "0.1.0"
