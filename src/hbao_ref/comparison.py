"""Comparing a port's output with the reference: ``hbao_ref.comparison.compare`` and ``hbao-ref compare``.

* :func:`compare` takes two images (arrays or files) and returns a
  :class:`CompareReport`: max absolute error, mean absolute error, RMSE, PSNR
  (peak 1), the 99th and 99.9th percentiles of the error, the fraction of
  pixels beyond the tolerance and the worst pixels (darker or brighter), over
  the foreground when it is known and over all pixels; it can write a signed
  heat-map PNG with a legend (blue: port darker, red: port brighter).
* :func:`compare_files`, :class:`Recompute` (against a reference recomputed
  from inputs), :func:`compare_stages` and :data:`STAGE_RULES` (stage dumps)
  live in :mod:`hbao_ref.comparison_stages` and are re-exported here, so
  ``from hbao_ref.comparison import compare_files`` works. The ``hbao-ref
  compare`` sub-command (exit status 0 within tolerance, 1 beyond, 2 on bad
  input) is in the ``cli`` package, the top layer.

Pass rule: a comparison passes when the fraction of judged pixels whose
error exceeds ``tolerance`` is at most ``max_fraction`` (default 0: every
pixel within ``tolerance``). The error of a pixel is ``|candidate - reference|``
(the largest over channels for multi-channel images); two NaNs, or two equal
infinities, are equal (stage dumps hold NaN at background); a NaN or infinity
on one side only is an infinite error. Which tolerances suit a float32 port is
explained, with measurements, in ``docs/tolerances.md``. Nothing to compare
(an empty mask or foreground, an empty stage dump, no stage in common) is bad
input (:class:`hbao_ref.io.InputError`; exit 2).
"""

from __future__ import annotations

from ._compat import moved_to_cli
from ._compare_images import (
    EXIT_PASS,
    EXIT_FAIL,
    EXIT_BAD_INPUT,
    Worst,
    CompareReport,
    load_image,
    compare,
    heatmap_image,
    heatmap_with_legend,
)
from .comparison_stages import (
    STAGE_ORDER,
    STAGE_RULES,
    Recompute,
    StageRule,
    StagesReport,
    compare_files,
    compare_stages,
    stage_rules_markdown,
)

__all__ = [
    "EXIT_PASS",
    "EXIT_FAIL",
    "EXIT_BAD_INPUT",
    "Worst",
    "CompareReport",
    "Recompute",
    "StagesReport",
    "StageRule",
    "STAGE_RULES",
    "stage_rules_markdown",
    "load_image",
    "compare",
    "compare_files",
    "compare_stages",
    "heatmap_image",
    "heatmap_with_legend",
]

# Documented, tested (doctests) and pickled as this module's (the module they are written in is private;
# load_image is hbao_ref.io's and stays so).
for _obj in (Worst, CompareReport, compare, heatmap_image, heatmap_with_legend):
    _obj.__module__ = __name__
del _obj


def __getattr__(name):
    # the command line's own functions moved to the cli package (_compat.MOVED_TO_CLI), with a DeprecationWarning
    return moved_to_cli(__name__, name)
