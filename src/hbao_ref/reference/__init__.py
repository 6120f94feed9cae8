"""The slow, obviously correct twins of the fast paths: the paper's estimator for one pixel in plain Python.

:mod:`hbao_ref.reference.estimator` transcribes docs/algorithm.md, steps 1-8 and every switch of
:class:`hbao_ref.HBAOParams`, one pixel, one direction, one sample at a time, from the text and not
from the vectorised code; the tests hold :func:`hbao_ref.hbao` equal to it. :mod:`hbao_ref.reference.ndotv`
does the same for ``estimator="ndotv"`` (docs/algorithm.md, "The N.V estimator", N1-N6) and its converged limit. It is the specification
a port author can read. Conventions: docs/conventions.md.
"""

from .estimator import hbao_loop
from .ndotv import ndotv_loop

__all__ = ["accessibility"]


def accessibility(depth, cam, params, *, normals=None, noise=None):
    """The slow twin's accessibility image, ``(H, W)`` float64, for either estimator: ``params.estimator``
    picks :func:`hbao_ref.reference.estimator.hbao_loop` (``"horizon"``) or
    :func:`hbao_ref.reference.ndotv.ndotv_loop` (``"ndotv"``). Conventions: docs/conventions.md."""
    loop = ndotv_loop if params.estimator == "ndotv" else hbao_loop
    return loop(depth, cam, params, normals=normals, noise=noise)
