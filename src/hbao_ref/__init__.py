"""hbao-ref: the reference implementation of horizon-based ambient occlusion (HBAO).

Conventions (frames, pixel centres, depth and normal encodings, what 0 and 1
mean) are defined once in ``docs/conventions.md``; which slide or source each
step follows is in ``docs/algorithm.md``.
"""

from .blur import bilateral_upsample_blur, cross_bilateral_blur, half_resolution_shape, sigma_range_from_sharpness
from .camera import Camera
from .comparison import compare
from .estimator import STAGES, converged_hbao, hbao
from .geometry import reconstruct_normals
from .noise import noise_texture
from .params import BlurParams, HBAOParams
from .pipeline import apply_ao, render
from .resolution import downsample_depth, half_camera

__all__ = [
    "Camera", "HBAOParams", "BlurParams",
    "hbao", "converged_hbao", "noise_texture", "reconstruct_normals", "STAGES",
    "cross_bilateral_blur", "bilateral_upsample_blur", "half_resolution_shape", "sigma_range_from_sharpness",
    "downsample_depth", "half_camera", "render", "apply_ao", "compare",
]
__version__ = "0.1.0"
