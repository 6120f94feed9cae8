"""hbao-ref: the reference implementation of horizon-based ambient occlusion (HBAO).

Conventions (frames, pixel centres, depth and normal encodings, what 0 and 1
mean) are defined once in ``docs/conventions.md``; which slide or source each
step follows is in ``docs/algorithm.md``.
"""

from .camera import Camera

__all__ = ["Camera"]
__version__ = "0.1.0"
