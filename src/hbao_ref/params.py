"""Parameters of the estimator (:class:`HBAOParams`) and of the blur (:class:`BlurParams`).

Both are frozen dataclasses that validate themselves on construction (a bad
value raises ``ValueError`` naming the field; the checks are in
``hbao_ref._validate``) and round-trip through JSON (``to_json`` /
``from_json``; unknown keys are rejected, and every value must have its JSON
type: a number, not a string holding one; an integer field takes an integral
number only). The bounds and why: ``docs/stability.md``, "The parameter
contract". Units and
conventions: ``docs/conventions.md``; what each parameter does to the
algorithm: ``docs/algorithm.md``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field

import numpy as np

from . import _validate as _v

__all__ = ["HBAOParams", "BlurParams", "PRESETS", "check_params"]

FALLOFFS = ("quadratic", "none")
OFFSCREEN = ("clamp", "skip", "edge_depth")
ANGLE_BIAS_MODES = ("angle", "tangent")
TANGENTS = ("slice", "direction")
SNAPPINGS = ("sample", "step")
STEP_COUNTS = ("floor", "sdk", "fixed")
NOISE = ("texture", "none")
BORDERS = ("nearest", "skip")
RANGE_REFERENCES = ("depth", "plane", "slope")
UPSAMPLINGS = ("joint", "nearest_depth")
JITTERS = ("pixel", "direction", "step")
DEPTH_MIPS = ("none", "nearest")
ESTIMATORS = ("horizon", "ndotv")
MARCH_STARTS = ("step", "pixel")
DEINTERLEAVES = (1, 4)


# The checks live in hbao_ref._validate; these names stay importable from here for the
# modules that still use them (io, comparison) until they switch over.
is_real_dtype = _v.is_real_dtype
_number = _v.number
_integer = _v.integer
_choice = _v.choice

#: Upper bound of ``directions`` and ``steps`` (docs/stability.md, "The parameter contract"): 16 times
#: converged_hbao's default of 256 directions and 64 times the SDK's largest step counts. The
#: work is linear in each: 4096 directions (or 4096 steps with a radius beyond the image) take
#: about a minute on a 32x24 image on the development machine, so 2**16 would take a quarter of
#: an hour there and days on a real image.
MAX_COUNT = 2**12
#: Upper bound of ``noise_size``: a 4096 x 4096 tile (268 MB of float64) covers a 4K UHD image
#: (3840 x 2160) without repeating; larger tiles only cost memory.
MAX_NOISE_SIZE = 2**12
#: Upper bound of ``seed``: NumPy's PCG64 takes any non-negative integer, but JSON readers other
#: than Python's lose integers beyond 2**53; 2**63 - 1 keeps the seed an int64 everywhere.
MAX_SEED = 2**63 - 1
#: Upper bound of ``BlurParams.radius_px``. The work of a pass is capped at the image's size
#: (hbao_ref.blur), so the bound only keeps the tail sums and the kernel table small.
MAX_BLUR_RADIUS = 2**16
#: Lower bound of ``BlurParams.sigma_spatial`` in pixels. The weight of the nearest
#: half-resolution tap, 0.5 px away, is exp(-0.125 / sigma^2): below sigma = 0.035 it underflows
#: float32 (exp(-103)), and the upsampling would fall back to its no-weight rule instead of
#: tending to its sigma -> 0 limit (nearest-neighbour upsampling); 0.05 keeps a margin (exp(-50)).
#: At full resolution every off-centre weight is then already below exp(-200): no blur, which is
#: asked for with radius_px = 0.
MIN_SIGMA_SPATIAL = 0.05
#: Upper bound of ``HBAOParams.contrast``. The SDK hosts upload 1.25-2.8 (docs/porting.md); any
#: contrast above 1e6 maps every occlusion above 1e-6 to 0. The bound keeps the factor finite
#: in float32 (max 3.4e38), the dtype GPU ports and ``dtype=np.float32`` work in.
MAX_CONTRAST = 1e6
#: Upper bound of ``HBAOParams.sky_depth``: a far plane, finite in float32 (max 3.4e38).
MAX_SKY_DEPTH = 1e30
#: Upper bound of ``BlurParams.normal_power``. SVGF uses 128; a unit normal stored in float32 has
#: ``|n|^2`` within about 1e-7 of 1, so the centre tap's normal weight ``(n.n)^p`` stays above 0.99
#: for every ``p`` up to this bound (the weight sums stay >= 0.99 and never vanish).
MAX_NORMAL_POWER = 1e4
#: Bounds of ``HBAOParams.spacing_power``: beyond 4 the first of 6 samples sits at
#: 0.04 % of R_px (inside the centre texel at any radius below 2500 px); below 1/4 the samples bunch
#: at the rim, where the falloff weighs them least.
SPACING_POWER_BOUNDS = (0.25, 4.0)
#: Bounds of ``HBAOParams.power`` (the exponent of ``A ** power``). HBAO+ clamps its PowerExponent to
#: [1, 4] (ConstantBuffers.cpp, SetAOParameters); gl_ssao uploads its intensity (default 1.5) unclamped
#: above 0. 16 keeps ``A ** power`` of an A of 0.5 above 1e-5, well inside float32.
MAX_POWER = 16.0
#: Upper bound of ``HBAOParams.march_radius_scale``: gl_ssao marches half the falloff radius (0.5),
#: HBAO+ the whole of it (1.0); a march beyond the falloff radius only adds samples that weigh 0.
MAX_MARCH_RADIUS_SCALE = 1.0
#: Bounds of HBAO+'s SmallScaleAO and LargeScaleAO (ConstantBuffers.cpp, SetAOParameters: Clamp(.., 0, 2)).
SCALE_AO_BOUNDS = (0.0, 2.0)
#: The HBAO+ lineage's fields and their defaults (docs/algorithm.md, "The N.V estimator"): with
#: ``estimator="horizon"`` each must keep its default (they are defined for ``"ndotv"`` only).
NDOTV_FIELDS = dict(ndotv_bias=0.0, power=1.0, march_radius_scale=1.0, march_start="step", deinterleave=1,
                    small_scale_ao=None, large_scale_ao=1.0)
#: Fields of the horizon estimator that ``estimator="ndotv"`` does not read: its term has no horizon
#: and no angle bias. The switches that choose how a horizon starts (``angle_bias_mode``, ``tangent``)
#: raise with "ndotv" instead, since a value other than their default would be silently dropped.
NDOTV_IGNORES = ("angle_bias_deg",)

#: Upper bound of ``HBAOParams.mip_footprint``: a footprint four times the spacing of the samples
#: already overlaps the next three samples' footprints on each side.
MAX_MIP_FOOTPRINT = 4.0


class _JSONMixin:
    _INF_FIELDS: tuple = ()

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        for k, v in d.items():
            if isinstance(v, float) and math.isinf(v):
                d[k] = "inf" if v > 0 else "-inf"
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict):
        if not isinstance(d, dict):
            raise ValueError(f"{cls.__name__} expects a JSON object, got {type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"{cls.__name__}: unknown parameter(s) {', '.join(unknown)}")
        kw = {}
        for k, v in d.items():
            # JSON has no infinity: to_dict writes it as a string, read back only where inf is valid.
            # Every other value must already have its JSON type (numbers as numbers, not strings).
            if k in cls._INF_FIELDS and isinstance(v, str) and v in ("inf", "Infinity"):
                v = math.inf
            kw[k] = v
        return cls(**kw)

    @classmethod
    def from_json(cls, text: str):
        return cls.from_dict(json.loads(text))

    def replace(self, **changes):
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True, kw_only=True)
class HBAOParams(_JSONMixin):
    """Parameters of the horizon-based estimator (:func:`hbao_ref.hbao`).

    Attributes
    ----------
    radius : float
        Eye-space AO radius ``R`` (> 0, same units as depth).
    directions : int
        Number of screen directions ``N`` per pixel, in ``[1, 4096]``.
    steps : int
        Maximum samples per direction, in ``[1, 4096]``; a pixel uses
        ``min(steps, floor(R_px))`` (the march stops at the largest such
        count of its tile, so a large ``steps`` costs nothing beyond it).
    angle_bias_deg : float
        Angle bias in degrees, in ``[0, 90)``: the horizon starts at
        ``t + bias`` (clamped to 90 degrees).
    falloff : {"quadratic", "none"}
        Per-sample attenuation ``W(r) = 1 - r^2`` or ``W = 1``.
    max_radius_px : float or None
        Optional limit of the projected radius in pixels (>= 1): with
        ``step_count="floor"`` the radius is clamped to it; with ``"sdk"`` the
        step count is cut instead, as the SDK's ``MaxRadiusPixels``
        (docs/porting.md).
    offscreen : {"clamp", "skip", "edge_depth"}
        Samples off the image: clamped to the edge texel (its own point),
        ignored, or (``"edge_depth"``, a clamp-to-edge fetch) unprojected at
        their own off-screen texel with the edge texel's depth; the last also
        applies to the neighbours of normal and tangent reconstruction.
    noise : {"texture", "none"}
        Per-pixel rotation and jitter from :func:`hbao_ref.noise_texture`, or
        none (rotation 0, jitter 0).
    noise_size : int
        Side of the tiled noise texture, in ``[1, 4096]`` (default 4: 16
        stratified rotations and jitters, evenly averaged by the blur).
    seed : int
        Seed of the noise texture, in ``[0, 2**63 - 1]``.
    background_depth : float
        Depth at or beyond which a pixel is background (default ``inf``).
    angle_bias_mode : {"angle", "tangent"}
        ``"angle"``: the horizon starts at ``sin(min(t + bias, 90 deg))``;
        ``"tangent"`` (the DX11 sample's ``TanAngleBias``):
        ``tan h0 = tan t + tan(bias)``.
    tangent : {"slice", "direction"}
        ``"slice"``: the tangent of each sample's own slice (the plane of V and
        D); ``"direction"`` (the SDK's normal mode): one tangent per direction,
        ``T = dx dPdu + dy dPdv`` from ``min_diff`` tangents, with the SDK's
        update rule on raw elevations.
    snapping : {"sample", "step"}
        ``"sample"``: each sample snapped to its texel from the pixel centre;
        ``"step"`` (the SDK): the jitter offset and the step vector rounded to
        whole texels, then accumulated.
    step_count : {"floor", "sdk"}
        ``"floor"``: ``min(steps, floor(R_px))`` samples; ``"sdk"``: the SDK's
        ``min(steps, R_px)`` without flooring, cut by ``max_radius_px``.
    sky_depth : float or None
        ``None``: background never occludes; a depth (> 0): background texels
        read as geometry at that depth (a depth buffer cleared to the far
        plane), for samples and for normal and tangent reconstruction.
        Background pixels themselves still output 1.
    contrast : float
        Output ``clamp(1 - contrast (1 - A), 0, 1)`` (>= 0; the SDK's
        ``1 - ao Contrast``); 1 leaves ``A`` as it is.
    spacing_power : float
        Where the samples go along a direction, in ``[0.25, 4]``:
        sample ``j`` of ``n`` at ``(n + 1) step ((j + 1 + s) / (n + 1))^p``
        pixels (XeGTAO's ``SampleDistributionPower``); 1, the default, is the
        seed's uniform ``(j + 1 + s) step``.
    jitter : {"pixel", "direction", "step"}
        The jitter ``s`` of a sample: the pixel's noise value for every
        direction and step (the seed), ``frac(s + frac(k phi))`` per direction
        ``k``, or ``frac(s + frac((k + j N) phi))`` per step ``j`` (XeGTAO's
        ``stepNoise``), ``phi = 0.618...`` (the R1 sequence). The SDK step cut
        (``step_count="sdk"``) keeps the pixel's ``s``.
    depth_mip : {"none", "nearest"}
        ``"nearest"``: a sample inside the image is moved to the nearest texel
        (least depth) of the square footprint it stands for, of half-width
        ``2^L - 1`` texels, ``L = floor(log2(1 + f))``, ``f`` half the spacing
        to the previous sample times ``mip_footprint`` (a nearest-surface
        hierarchical-Z lookup that keeps the texel's own position).
    mip_footprint : float
        Scale of the footprint of ``depth_mip`` (``(0, 4]``, default 1).
    estimator : {"horizon", "ndotv"}
        ``"horizon"`` (default): the seed's horizon integral (steps 5-8).
        ``"ndotv"``: the HBAO+ lineage's sum of
        ``clamp(n.V/|V| - ndotv_bias, 0, 1) clamp(1 - |V|^2/R^2, 0, 1)`` over
        every sample, its mean times ``1 / (1 - ndotv_bias)``, then
        ``A = clamp(1 - 2 AO, 0, 1)`` (gl_ssao ``hbao.frag.glsl``, HBAO+
        ``CoarseAO_PS.hlsl``; docs/algorithm.md, "The N.V estimator").
    ndotv_bias : float
        HBAO+'s NDotVBias, in ``[0, 1)`` (``"ndotv"`` only).
    power : float
        ``A ** power``, applied last to foreground pixels, in ``(0, 16]``
        (HBAO+'s PowerExponent, gl_ssao's intensity; ``"ndotv"`` only).
    march_radius_scale : float
        The march's projected radius relative to ``R_px``, in ``(0, 1]``; the
        falloff keeps ``radius`` (gl_ssao 0.5, HBAO+ 1; ``"ndotv"`` only).
    march_start : {"step", "pixel"}
        Sample ``m`` at ``(m + 1 + s) step`` (default) or at ``1 + (m + s) step``
        texels (the HBAO+ lineage; ``"ndotv"`` only).
    deinterleave : {1, 4}
        4: each pixel is computed in its layer ``(y mod 4, x mod 4)``, the
        march on the quarter-resolution grid of that layer (``"ndotv"`` only).
    small_scale_ao : float or None
        ``None``: every sample weighs 1 (gl_ssao). A number in ``[0, 2]``:
        HBAO+'s SmallScaleAO, the first sample of each direction weighs
        ``2 small_scale_ao`` (``"ndotv"`` only).
    large_scale_ao : float
        HBAO+'s LargeScaleAO in ``[0, 2]``, the weight of samples ``2..steps``;
        needs ``small_scale_ao``.

    ``step_count="fixed"`` (``"ndotv"`` only) always takes ``steps`` samples, with
    ``step = R / (steps + 1)``, no ``floor(R_px)`` cut and no early out.

    The sampling options (``spacing_power``, ``jitter``, ``depth_mip``) need
    ``snapping="sample"``; docs/algorithm.md, "Sample placement".

    Presets of the SDK and the DX11 sample: :meth:`preset` (docs/porting.md).
    Conventions: ``docs/conventions.md``; algorithm: ``docs/algorithm.md``.
    Every field is keyword-only.

    >>> p = HBAOParams(radius=0.5, directions=8)
    >>> p.steps, p.angle_bias_deg  # the defaults of the rest
    (6, 30.0)
    >>> p.replace(steps=4).steps  # frozen: a changed copy
    4
    >>> HBAOParams(radius=-1.0)
    Traceback (most recent call last):
    ...
    ValueError: radius must be > 0, got -1.0
    """

    radius: float = 1.0
    directions: int = 6
    steps: int = 6
    angle_bias_deg: float = 30.0
    falloff: str = "quadratic"
    max_radius_px: float | None = None
    offscreen: str = "clamp"
    noise: str = "texture"
    noise_size: int = 4
    seed: int = 0
    background_depth: float = math.inf
    angle_bias_mode: str = "angle"
    tangent: str = "slice"
    snapping: str = "sample"
    step_count: str = "floor"
    sky_depth: float | None = None
    contrast: float = 1.0
    spacing_power: float = 1.0
    jitter: str = "pixel"
    depth_mip: str = "none"
    mip_footprint: float = 1.0
    estimator: str = "horizon"
    ndotv_bias: float = 0.0
    power: float = 1.0
    march_radius_scale: float = 1.0
    march_start: str = "step"
    deinterleave: int = 1
    small_scale_ao: float | None = None
    large_scale_ao: float = 1.0

    _INF_FIELDS = ("background_depth",)

    def to_dict(self) -> dict:
        """The fields as JSON values; the HBAO+ lineage's are left out at their defaults (``estimator="horizon"``),
        so that the settings files written before them stay byte-identical (``from_dict`` fills them in)."""
        d = super().to_dict()
        if d["estimator"] == "horizon":
            del d["estimator"]
            for k, v in NDOTV_FIELDS.items():
                if d[k] == v:
                    del d[k]
        return d

    def __post_init__(self):
        s = object.__setattr__
        s(self, "radius", _v.number("radius", self.radius, lo=0.0, lo_open=True))
        s(self, "directions", _v.integer("directions", self.directions, hi=MAX_COUNT))
        s(self, "steps", _v.integer("steps", self.steps, hi=MAX_COUNT))
        s(self, "angle_bias_deg", _v.number("angle_bias_deg", self.angle_bias_deg, lo=0.0, hi=90.0, hi_open=True))
        s(self, "falloff", _v.choice("falloff", self.falloff, FALLOFFS))
        if self.max_radius_px is not None:
            s(self, "max_radius_px", _v.number("max_radius_px", self.max_radius_px, lo=1.0))
        s(self, "offscreen", _v.choice("offscreen", self.offscreen, OFFSCREEN))
        s(self, "noise", _v.choice("noise", self.noise, NOISE))
        s(self, "noise_size", _v.integer("noise_size", self.noise_size, hi=MAX_NOISE_SIZE))
        s(self, "seed", _v.integer("seed", self.seed, lo=0, hi=MAX_SEED))
        s(self, "background_depth", _v.number("background_depth", self.background_depth, lo=0.0, lo_open=True,
                                              allow_inf=True))
        s(self, "angle_bias_mode", _v.choice("angle_bias_mode", self.angle_bias_mode, ANGLE_BIAS_MODES))
        s(self, "tangent", _v.choice("tangent", self.tangent, TANGENTS))
        s(self, "snapping", _v.choice("snapping", self.snapping, SNAPPINGS))
        s(self, "step_count", _v.choice("step_count", self.step_count, STEP_COUNTS))
        if self.sky_depth is not None:
            s(self, "sky_depth", _v.number("sky_depth", self.sky_depth, lo=0.0, lo_open=True, hi=MAX_SKY_DEPTH))
        s(self, "contrast", _v.number("contrast", self.contrast, lo=0.0, hi=MAX_CONTRAST))
        lo, hi = SPACING_POWER_BOUNDS
        s(self, "spacing_power", _v.number("spacing_power", self.spacing_power, lo=lo, hi=hi))
        s(self, "jitter", _v.choice("jitter", self.jitter, JITTERS))
        s(self, "depth_mip", _v.choice("depth_mip", self.depth_mip, DEPTH_MIPS))
        s(self, "mip_footprint", _v.number("mip_footprint", self.mip_footprint, lo=0.0, lo_open=True,
                                           hi=MAX_MIP_FOOTPRINT))
        if self.snapping != "sample":
            for name, default in (("spacing_power", 1.0), ("jitter", "pixel"), ("depth_mip", "none")):
                if getattr(self, name) != default:
                    raise ValueError(f"{name}={getattr(self, name)!r} needs snapping='sample', "
                                     f"got snapping={self.snapping!r}")
        self._check_ndotv_fields()

    def _check_ndotv_fields(self):
        """The HBAO+ lineage's fields (docs/algorithm.md, "The N.V estimator"): bounds, then combinations."""
        s = object.__setattr__
        s(self, "estimator", _v.choice("estimator", self.estimator, ESTIMATORS))
        s(self, "ndotv_bias", _v.number("ndotv_bias", self.ndotv_bias, lo=0.0, hi=1.0, hi_open=True))
        s(self, "power", _v.number("power", self.power, lo=0.0, lo_open=True, hi=MAX_POWER))
        s(self, "march_radius_scale", _v.number("march_radius_scale", self.march_radius_scale, lo=0.0,
                                                lo_open=True, hi=MAX_MARCH_RADIUS_SCALE))
        s(self, "march_start", _v.choice("march_start", self.march_start, MARCH_STARTS))
        g = _v.integer("deinterleave", self.deinterleave, lo=1, hi=4)
        if g not in DEINTERLEAVES:
            raise ValueError(f"deinterleave must be one of 1, 4, got {self.deinterleave!r}")
        s(self, "deinterleave", g)
        lo, hi = SCALE_AO_BOUNDS
        if self.small_scale_ao is not None:
            s(self, "small_scale_ao", _v.number("small_scale_ao", self.small_scale_ao, lo=lo, hi=hi))
        s(self, "large_scale_ao", _v.number("large_scale_ao", self.large_scale_ao, lo=lo, hi=hi))
        if self.small_scale_ao is None and self.large_scale_ao != 1.0:
            raise ValueError(f"large_scale_ao={self.large_scale_ao!r} needs small_scale_ao set (HBAO+'s "
                             "SmallScaleAO and LargeScaleAO come as a pair), got small_scale_ao=None")
        if self.estimator == "horizon":
            if self.step_count == "fixed":
                raise ValueError("step_count='fixed' needs estimator='ndotv', got estimator='horizon'")
            for name, default in NDOTV_FIELDS.items():
                if getattr(self, name) != default:
                    raise ValueError(f"{name}={getattr(self, name)!r} needs estimator='ndotv', "
                                     f"got estimator='horizon'")
            return
        # "ndotv": the switches that choose how a horizon starts or where the samples of the
        # horizon march go have no meaning here; refused rather than silently dropped.
        for name, default in (("angle_bias_mode", "angle"), ("tangent", "slice"), ("snapping", "sample"),
                              ("spacing_power", 1.0), ("depth_mip", "none")):
            if getattr(self, name) != default:
                raise ValueError(f"{name}={getattr(self, name)!r} needs estimator='horizon', got estimator='ndotv' "
                                 f"(docs/algorithm.md, 'The N.V estimator')")

    @property
    def placed(self) -> bool:
        """True when a sampling option (spacing, jitter, depth MIP) moves the samples off the seed's places."""
        return self.spacing_power != 1.0 or self.jitter != "pixel" or self.depth_mip != "none"

    @classmethod
    def preset(cls, name: str, **overrides) -> "HBAOParams":
        """The settings of a named port (:data:`PRESETS`), with ``overrides`` applied on top.

        ``"sdk_normal"``: the DX10 SDK sample's normal mode; ``"sdk_quality"``:
        its quality mode (the tangent recomputed at each snapped sample);
        ``"dx11"``: the DX11 HBAO sample; ``"low_bias"`` (not a port): the
        sample placement (power-law spacing, 6 directions x 7 steps),
        which cuts the bias of the seed's 6x6 against converged HBAO by 31-45 %
        at 1.09-1.12x its time. Which switch each sets, and why:
        docs/porting.md. Unknown names raise ``ValueError`` listing the known ones.

        >>> HBAOParams.preset("dx11").angle_bias_mode
        'tangent'
        >>> HBAOParams.preset("sdk_normal", radius=0.5).radius
        0.5
        """
        if name not in PRESETS:
            raise ValueError(f"preset must be one of {', '.join(map(repr, PRESETS))}, got {name!r}")
        return cls(**{**PRESETS[name]["params"], **overrides})


#: The named presets of :meth:`HBAOParams.preset`: name -> ``{"params": fields, "source": what it follows}``.
#: A new port is one more entry (docs/porting.md, "Presets"): only the fields it changes from the defaults.
PRESETS = {
    "sdk_normal": {
        "source": "NVIDIA DX10 SDK HorizonBasedAOEngine.fx, AccumulatedHorizonOcclusion (normal quality), "
                  "host defaults of HorizonBasedAOEngine.cpp",
        "params": dict(directions=16, steps=8, angle_bias_deg=30.0, angle_bias_mode="angle", tangent="direction",
                       snapping="step", offscreen="edge_depth", step_count="sdk",
                       contrast=1.4 / (1.0 - math.sin(math.radians(30.0)))),
    },
    "sdk_quality": {
        "source": "NVIDIA DX10 SDK HorizonBasedAOEngine.fx, AccumulatedHorizonOcclusion_Quality",
        "params": dict(directions=16, steps=8, angle_bias_deg=30.0, angle_bias_mode="tangent", tangent="slice",
                       snapping="sample", offscreen="edge_depth", step_count="sdk",
                       contrast=1.4 / (1.0 - math.sin(math.radians(30.0)))),
    },
    "dx11": {
        "source": "NVIDIA DX11 HBAO sample (HorizonOcclusion, ComputeSteps, BiasedTangent), SAMPLE_FIRST_STEP 0",
        "params": dict(directions=8, steps=6, angle_bias_deg=30.0, angle_bias_mode="tangent", tangent="direction",
                       snapping="step", offscreen="edge_depth", step_count="sdk", noise_size=4, contrast=1.0),
    },
    "low_bias": {
        "source": "not a port: the sample placement of docs/algorithm.md (measured in docs/benchmarks.md, "
                  "'Sample placement'): XeGTAO's power-law sample spacing "
                  "(XeGTAO.hlsli, s = pow(s, SampleDistributionPower); its default 2 measured within noise of 1.75) "
                  "and a 7th step, 1.09-1.12x the time of the seed's 6x6 (measured at 1600x1200)",
        "params": dict(spacing_power=1.75, steps=7),
    },
    "gl_ssao": {
        "source": "nvpro-samples/gl_ssao hbao.frag.glsl (classic path, AO_DEINTERLEAVED 0): NUM_STEPS 4, "
                  "NUM_DIRECTIONS 8 (lines 54-55, at f6b010d), ComputeAO (175-183), ComputeCoarseAO (205-245); ssao.cpp host "
                  "defaults intensity 1.5, bias 0.1 (158-159), RadiusToScreen = R 0.5 projScale (739), PowExponent = "
                  "intensity (742), AOMultiplier = 1 / (1 - NDotVBias) (744), GL_CLAMP_TO_EDGE depth (504-505)",
        "params": dict(estimator="ndotv", directions=8, steps=4, ndotv_bias=0.1, power=1.5, march_radius_scale=0.5,
                       step_count="fixed", march_start="pixel", offscreen="edge_depth"),
    },
    "gl_ssao_cacheaware": {
        "source": "nvpro-samples/gl_ssao hbao.frag.glsl with AO_DEINTERLEAVED 1 (the 'cache-aware' path): "
                  "RadiusPixels /= 4 (208), quarter-resolution snapping (230), the layer's jitter g_Jitter (197), "
                  "full-resolution normals (256-257); ssao.cpp float2Offsets and jitters per layer (754-757)",
        "params": dict(estimator="ndotv", directions=8, steps=4, ndotv_bias=0.1, power=1.5, march_radius_scale=0.5,
                       step_count="fixed", march_start="pixel", offscreen="edge_depth", deinterleave=4),
    },
    "hbao_plus": {
        "source": "NVIDIAGameWorks/HBAOPlus 4.0 (ea2885c) CoarseAO_PS.hlsl: ComputeAO (146-154), ComputeCoarseAO "
                  "(189-231: NUM_STEPS 4, 8 directions, the first step into SmallScaleAO 216, the rest 220-223), "
                  "CoarseAO_PS (234-267); ConstantBuffers.cpp SetAORadiusConstants (77: RadiusToScreen = "
                  "R 0.5 / tan(fovy/2) H, i.e. R fy) and SetAOParameters (93-98); BlurY_PS.hlsl 45 (pow); "
                  "include/GFSDK_SSAO.h defaults (624-630: Bias 0.1, SmallScaleAO 1, LargeScaleAO 1, PowerExponent 2, "
                  "STEP_COUNT_4); PointClampSampler (CoarseAO_PS.hlsl 50). The clamps "
                  "of SetAOParameters (bias [0, 0.5], power [1, 4]) are the host's and are not enforced: "
                  "the preset's values lie inside them",
        "params": dict(estimator="ndotv", directions=8, steps=4, ndotv_bias=0.1, power=2.0, march_radius_scale=1.0,
                       step_count="fixed", march_start="pixel", deinterleave=4, offscreen="edge_depth",
                       small_scale_ao=1.0, large_scale_ao=1.0),
    },
}


@dataclass(frozen=True, kw_only=True)
class BlurParams(_JSONMixin):
    """Parameters of the cross bilateral blur (:func:`hbao_ref.cross_bilateral_blur`).

    The default kernel is 3x3 (``radius_px = 1``, spatial sigma 1 pixel): on the seed-scale
    benchmark (docs/benchmarks.md, "The defaults") at 1600x1200 it brings 6x6 AO closer to
    converged HBAO than no blur in RMSE and FLIP, at full and half resolution, on both scenes,
    while a 15x15 kernel (``radius_px=7``) moves it further away. The other defaults are the seed's.

    Attributes
    ----------
    radius_px : int
        Kernel radius in pixels, in ``[0, 2**16]``; the kernel is ``(2 r + 1)``
        wide. Taps beyond the image's size are summed in closed form, so the
        work is bounded by the image (hbao_ref.blur).
    sigma_spatial : float or None
        Spatial Gaussian sigma in pixels (>= 0.05, see ``MIN_SIGMA_SPATIAL``);
        ``None`` means ``(radius_px + 1) / 2`` (the HBAO+/scanberg choice).
    sigma_range : float
        Range Gaussian sigma on the eye-depth difference to the centre pixel
        (> 0). With ``range_mode="relative"`` (default) it is a fraction of the
        centre pixel's depth; with ``"absolute"`` it is in eye-space depth units.
    range_mode : {"relative", "absolute"}
        How ``sigma_range`` is read (see ``docs/algorithm.md``).
    separable : bool
        True: the seed's X-then-Y pass; False: the exact 2-D filter.
    border : {"nearest", "skip"}
        Taps outside the image: ``"nearest"`` repeats the edge pixel
        (scipy.ndimage's ``mode='nearest'``); ``"skip"`` drops them.
    normal_power : float
        Exponent ``p`` of the normal term ``max(0, n_p . n_q)^p`` (SVGF's ``sigma_n``), in
        ``[0, 1e4]``; ``0`` (default) turns it off. Needs the blur's ``normals=``.
    range_reference : {"depth", "plane", "slope"}
        What the range term compares a tap's depth with: the centre's depth (``"depth"``, default),
        its tangent plane (``"plane"``; needs ``normals=`` and ``camera=``), or HBAO+'s depth slope
        (``"slope"``: the centre's depth extrapolated from each side's first tap; separable passes
        at full resolution only). See ``docs/blur.md``.
    upsample : {"joint", "nearest_depth"}
        Half resolution only (:func:`hbao_ref.bilateral_upsample_blur`):
        ``"joint"`` (default, the seed's) blurs with half-resolution taps;
        ``"nearest_depth"`` first upsamples by NVIDIA's nearest-depth rule
        (bilinear where the four nearest half-resolution depths match the
        pixel's, else the nearest in depth), then runs the full-resolution blur.

    range_profile_scale, range_profile_near, range_profile_far : float
        HBAO+'s sharpness profile: the range term's sharpness ``1 / sigma_r`` is multiplied by
        ``lerp(scale, 1, clamp((z_p - near) / (far - near), 0, 1))``, ``z_p`` the centre's depth
        (scale in [0, 1e4]; 0 <= near < far, depth units). ``scale = 1`` (default) is off (docs/blur.md).

    Conventions: ``docs/conventions.md``. Every field is keyword-only. The fields
    after ``border`` are left out of ``to_dict``/``to_json`` at their defaults, so
    the settings files without them (data/golden) stay byte-identical.

    >>> b = BlurParams(radius_px=4, separable=False)  # the exact 2-D filter
    >>> b.sigma_range, b.range_mode
    (0.05, 'relative')
    >>> BlurParams(radius_px=-1)
    Traceback (most recent call last):
    ...
    ValueError: radius_px must be an integer in [0, 65536], got -1
    """

    radius_px: int = 1
    sigma_spatial: float | None = None
    sigma_range: float = 0.05
    range_mode: str = "relative"
    separable: bool = True
    border: str = "nearest"
    normal_power: float = 0.0
    range_reference: str = "depth"
    upsample: str = "joint"
    range_profile_scale: float = 1.0
    range_profile_near: float = 0.0
    range_profile_far: float = 1.0

    _INF_FIELDS = ("sigma_range",)
    # Left out of to_dict() at these values (the seed's depth-only blur): older files stay byte-identical.
    _OMIT_AT_DEFAULT = {"normal_power": 0.0, "range_reference": "depth", "upsample": "joint",
                        "range_profile_scale": 1.0, "range_profile_near": 0.0, "range_profile_far": 1.0}

    def __post_init__(self):
        s = object.__setattr__
        s(self, "radius_px", _v.integer("radius_px", self.radius_px, lo=0, hi=MAX_BLUR_RADIUS))
        if self.sigma_spatial is not None:
            s(self, "sigma_spatial", _v.number("sigma_spatial", self.sigma_spatial, lo=MIN_SIGMA_SPATIAL))
        s(self, "sigma_range", _v.number("sigma_range", self.sigma_range, lo=0.0, lo_open=True, allow_inf=True))
        s(self, "range_mode", _v.choice("range_mode", self.range_mode, ("relative", "absolute")))
        s(self, "separable", _v.boolean("separable", self.separable))
        s(self, "border", _v.choice("border", self.border, BORDERS))
        s(self, "normal_power", _v.number("normal_power", self.normal_power, lo=0.0, hi=MAX_NORMAL_POWER))
        s(self, "range_reference", _v.choice("range_reference", self.range_reference, RANGE_REFERENCES))
        s(self, "upsample", _v.choice("upsample", self.upsample, UPSAMPLINGS))
        s(self, "range_profile_scale", _v.number("range_profile_scale", self.range_profile_scale, lo=0.0, hi=1e4))
        s(self, "range_profile_far", _v.number("range_profile_far", self.range_profile_far, lo=0.0, lo_open=True))
        s(self, "range_profile_near", _v.number("range_profile_near", self.range_profile_near, lo=0.0, hi=self.range_profile_far, hi_open=True))

    def to_dict(self) -> dict:
        d = super().to_dict()
        for k, v in self._OMIT_AT_DEFAULT.items():
            if d[k] == v:
                del d[k]
        return d

    @property
    def uses_normals(self) -> bool:
        """Whether a geometry term is on, so that the blur needs ``normals=``."""
        return self.normal_power > 0 or self.range_reference == "plane"

    @property
    def effective_sigma_spatial(self) -> float:
        return (self.radius_px + 1) / 2.0 if self.sigma_spatial is None else self.sigma_spatial


def check_params(params) -> HBAOParams:
    """The estimator's settings at an entry: ``HBAOParams()`` for None, else ``params``, which must be an
    :class:`HBAOParams` (a ``ValueError`` names the parameter). Conventions: docs/conventions.md."""
    params = HBAOParams() if params is None else params
    if not isinstance(params, HBAOParams):
        raise ValueError(f"params must be an HBAOParams, got {type(params).__name__}")
    return params
