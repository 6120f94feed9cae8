"""The stages of the algorithm: one registry of names, layouts, steps and meanings (docs/stages.md).

Every intermediate image that ``hbao(..., return_stages=True)`` and
``render(..., return_stages=True)`` return, that a stage dump holds
(:mod:`hbao_ref.stages_io`) and that a comparison visits, is one
:class:`Stage` of :data:`REGISTRY`. Every other list of stages is derived from
it:

* :data:`STAGES` - the estimator's stages, ``name -> (shape, meaning)``
  (re-exported as :data:`hbao_ref.STAGES`);
* :data:`STAGE_DOCS` - every stage, ``name -> (layout, meaning, step)``, as a
  stage dump's index records it;
* :data:`STAGE_ORDER` - every stage in the order of the algorithm (the order
  in which a comparison looks for the first stage where a port departs);
* :data:`PER_PIXEL` - the stages whose value at a pixel feeds only that
  pixel's accessibility;
* :data:`AO_STAGES` - the stages that hold an accessibility.

``step`` is the step of docs/algorithm.md that computes the stage (``"1"`` to
``"8"``) or the pipeline function (``"pipeline: ..."``); ``rank`` is where the
stage sits in the algorithm (0: before step 1, the half-resolution depth; 9:
after step 8, the blur). Conventions (frames, what 0 and 1 mean):
docs/conventions.md.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Stage", "REGISTRY", "STAGES", "STAGE_DOCS", "STAGE_ORDER", "PER_PIXEL", "AO_STAGES", "LAYOUTS"]

#: The file layouts of a stage (docs/stages.md): channel Y; channels X, Y, Z; channels k00, k01, ...
LAYOUTS = ("scalar", "vector", "per_direction")


@dataclass(frozen=True)
class Stage:
    """One stage: its name, shape, file layout, algorithm step, meaning and who returns it."""

    name: str
    shape: str  # "(H, W)", "(H, W, 3)" or "(H, W, N)"
    layout: str  # one of LAYOUTS
    step: str  # the step of docs/algorithm.md ("1".."8") or "pipeline: <function>"
    rank: int  # position in the algorithm: the step number; 0 before step 1, 9 after step 8
    meaning: str
    producer: str  # "hbao" (hbao and render return it) or "render" (render only)
    per_pixel: bool  # its value at a pixel feeds only that pixel's accessibility
    is_ao: bool  # holds an accessibility (1 = unoccluded)


def _hbao(name, shape, layout, step, meaning, per_pixel=True, is_ao=False):
    return Stage(name, shape, layout, step, int(step), meaning, "hbao", per_pixel, is_ao)


#: Every stage, the estimator's first (in the order hbao returns them), then the pipeline's.
REGISTRY: tuple[Stage, ...] = (
    _hbao("positions", "(H, W, 3)", "vector", "1",
          "eye-space position of each pixel centre (step 1); NaN at background", per_pixel=False),
    _hbao("normals", "(H, W, 3)", "vector", "2", "unit eye-space normal used (step 2); NaN at background"),
    _hbao("radius_px", "(H, W)", "scalar", "3", "projected radius R_px after clamps (step 3); 0 at background"),
    _hbao("steps", "(H, W)", "scalar", "3",
          "samples per direction, min(steps, floor(R_px)); 0 = not marched (step 3)"),
    _hbao("rotation", "(H, W)", "scalar", "4", "rotation fraction u read from the noise (step 4)"),
    _hbao("jitter", "(H, W)", "scalar", "4", "jitter s read from the noise (step 4)"),
    _hbao("sin_h", "(H, W, N)", "per_direction", "6",
          "sin(phi) of the sample that set the horizon of direction k; NaN if none (step 6)"),
    _hbao("sin_t", "(H, W, N)", "per_direction", "5", "sin(t + bias) of that same sample (step 5); NaN if none"),
    _hbao("a_max", "(H, W, N)", "per_direction", "6",
          "final horizon above the tangent, sin_h - sin_t; 0 if none (step 6)"),
    _hbao("wao", "(H, W, N)", "per_direction", "6", "WAO of direction k, the attenuated sum (step 6)"),
    _hbao("ao", "(H, W)", "scalar", "8", "accessibility A = clip(1 - mean_k WAO, 0, 1) (step 8)", is_ao=True),
    Stage("depth_half", "(H, W)", "scalar", "pipeline: downsample_depth", 0,
          "half-resolution linear depth the estimator ran on (render, resolution='half'); +inf at background",
          "render", per_pixel=False, is_ao=False),
    Stage("normals_half", "(H, W, 3)", "vector", "pipeline: downsample_depth", 0,
          "half-resolution normals given to the estimator (render, resolution='half', given normals only)",
          "render", per_pixel=False, is_ao=False),
    Stage("raw_ao", "(H, W)", "scalar", "8", 8, "the estimator's accessibility at its own resolution (= ao)",
          "render", per_pixel=True, is_ao=True),
    Stage("blurred_ao", "(H, W)", "scalar", "pipeline: blur", 9,
          "final accessibility after the cross bilateral blur (or joint bilateral upsampling at half "
          "resolution); = raw_ao at full resolution without blur", "render", per_pixel=False, is_ao=True),
)

_BY_NAME = {s.name: s for s in REGISTRY}

#: The estimator's stages (``hbao(..., return_stages=True)``): name -> (shape, meaning). See docs/stages.md.
STAGES: dict[str, tuple[str, str]] = {s.name: (s.shape, s.meaning) for s in REGISTRY if s.producer == "hbao"}

#: Every stage: name -> (layout, meaning, algorithm step), as a stage dump's index records it.
STAGE_DOCS: dict[str, tuple[str, str, str]] = {s.name: (s.layout, s.meaning, s.step) for s in REGISTRY}

#: Every stage in the order of the algorithm (stable: stages of one step keep the registry's order).
STAGE_ORDER: tuple[str, ...] = tuple(s.name for s in sorted(REGISTRY, key=lambda s: s.rank))

#: Stages whose value at a pixel feeds only that pixel's accessibility (positions and the half-resolution
#: inputs also feed the neighbours' samples; the blurred image mixes neighbours).
PER_PIXEL: tuple[str, ...] = tuple(n for n in STAGE_ORDER if _BY_NAME[n].per_pixel)

#: Stages that hold an accessibility.
AO_STAGES: tuple[str, ...] = tuple(n for n in STAGE_ORDER if _BY_NAME[n].is_ao)
