"""The slow per-pixel estimator: :mod:`hbao_ref.reference.estimator`, part of the package, re-exported here.

``hbao_pixel`` and ``hbao_loop`` here hand ``estimator="ndotv"`` to :mod:`hbao_ref.reference.ndotv` (which
imports the step-2 normal from the estimator's module, so the package's own modules cannot dispatch to
each other without a circle), so that one slow loop covers every field of HBAOParams.
"""

from hbao_ref.reference.estimator import *  # noqa: F401,F403
from hbao_ref.reference.estimator import __all__  # noqa: F401
from hbao_ref.reference.estimator import hbao_loop as _horizon_loop
from hbao_ref.reference.estimator import hbao_pixel as _horizon_pixel
from hbao_ref.reference.ndotv import ndotv_loop, ndotv_pixel


def hbao_pixel(depth, cam, params, i, j, *, normals=None, noise=None):
    """Accessibility A of pixel (i, j): the horizon estimator's slow loop, or the N.V estimator's."""
    if params.estimator == "ndotv":
        return ndotv_pixel(depth, cam, params, i, j, normals=normals, noise=noise)
    return _horizon_pixel(depth, cam, params, i, j, normals=normals, noise=noise)


def hbao_loop(depth, cam, params, *, normals=None, noise=None):
    """:func:`hbao_pixel` at every pixel, ``(H, W)`` float64."""
    loop = ndotv_loop if params.estimator == "ndotv" else _horizon_loop
    return loop(depth, cam, params, normals=normals, noise=noise)
