"""The options of ``hbao-ref``, and argv -> parameters -> :class:`hbao_ref.jobs.AOJob`.

Every option of a field of :class:`~hbao_ref.params.HBAOParams` or :class:`~hbao_ref.params.BlurParams`
stores into the field's own name (``dest``), so the parameters are read back from the namespace by
the fields of the classes (``dataclasses.fields``), and a bad value's one line names the flag found
on the parser: no list of field names is kept here. Conventions: docs/conventions.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import re

from ..io import DEPTH_ENCODINGS, NORMAL_ENCODINGS, read_json
from ..jobs import AOJob
from ..params import (ANGLE_BIAS_MODES, BORDERS, DEINTERLEAVES, DEPTH_MIPS, ESTIMATORS, FALLOFFS, JITTERS,
                      MARCH_STARTS, NOISE, OFFSCREEN, PRESETS, RANGE_REFERENCES, SNAPPINGS, STEP_COUNTS, TANGENTS,
                      UPSAMPLINGS, BlurParams, HBAOParams)

EXIT_OK, EXIT_BEYOND, EXIT_BAD_INPUT, EXIT_INTERNAL = 0, 1, 2, 3


class CLIError(ValueError):
    """Bad command-line input (exit code 2)."""


class Parser(argparse.ArgumentParser):
    """argparse with the exit contract: a usage error is one line on standard error, exit 2."""

    def error(self, message):
        message = " ".join(message.split())  # argparse's messages may span lines
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def integer_arg(text: str) -> int:
    """An integer option: decimal digits, or an integral number such as ``1e6`` (validated later
    by HBAOParams/BlurParams, which name the parameter and its bounds)."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid integer value: {text!r}") from None
    if not (v == v and abs(v) != float("inf") and v.is_integer()):
        raise argparse.ArgumentTypeError(f"invalid integer value: {text!r}")
    return int(v)


integer_arg.__name__ = "integer"


# ----------------------------------------------------------------------------- arguments

def add_estimator_args(p: argparse.ArgumentParser):
    """The estimator's options: one per field of HBAOParams, each stored into the field's name."""
    d = HBAOParams()
    g = p.add_argument_group("estimator (HBAOParams; docs/algorithm.md)")
    g.add_argument("--params", metavar="JSON", help="HBAOParams JSON file; the options below override its fields")
    g.add_argument("--preset", choices=tuple(PRESETS),
                   help="named settings: a port's (docs/porting.md, 'Presets'), or low_bias, the power-law sample "
                        "placement; the options below override them (not with --params)")
    g.add_argument("--radius", type=float, help=f"eye-space AO radius R, depth units (default {d.radius})")
    g.add_argument("--directions", type=integer_arg, help=f"directions per pixel (default {d.directions})")
    g.add_argument("--steps", type=integer_arg, help=f"samples per direction (default {d.steps})")
    g.add_argument("--bias", dest="angle_bias_deg", type=float, metavar="DEG",
                   help=f"angle bias in degrees, [0, 90) (default {d.angle_bias_deg})")
    g.add_argument("--falloff", choices=FALLOFFS, help=f"W(r) = 1 - r^2 or 1 (default {d.falloff})")
    g.add_argument("--max-radius-px", type=float,
                   help="limit of the projected radius, pixels: clamps it (--step-count floor) or cuts the step "
                        "count as the SDK's MaxRadiusPixels (--step-count sdk) (default: none)")
    g.add_argument("--offscreen", choices=OFFSCREEN, help=f"off-screen samples (default {d.offscreen})")
    g.add_argument("--angle-bias-mode", choices=ANGLE_BIAS_MODES,
                   help=f"bias added to the angle, or tan(bias) to tan t (DX11 TanAngleBias) "
                        f"(default {d.angle_bias_mode})")
    g.add_argument("--tangent", choices=TANGENTS,
                   help=f"per-sample slice tangent, or one SDK tangent per direction (default {d.tangent})")
    g.add_argument("--snapping", choices=SNAPPINGS,
                   help=f"snap each sample, or round the jitter offset and step vector (SDK) (default {d.snapping})")
    g.add_argument("--step-count", choices=STEP_COUNTS,
                   help=f"min(steps, floor(R_px)), or the SDK's ComputeSteps (default {d.step_count})")
    g.add_argument("--sky-depth", type=float, metavar="DEPTH",
                   help="background texels read as geometry at this depth (default: background never occludes)")
    g.add_argument("--contrast", type=float,
                   help=f"output clamp(1 - contrast (1 - A), 0, 1) (default {d.contrast})")
    g.add_argument("--noise", choices=NOISE, help=f"per-pixel rotation and jitter (default {d.noise})")
    g.add_argument("--noise-size", type=integer_arg, help=f"noise tile size (default {d.noise_size})")
    g.add_argument("--seed", type=integer_arg, help=f"noise seed (default {d.seed})")
    g.add_argument("--background-depth", type=float,
                   help="depth at or beyond which a pixel is background (default inf)")
    # the sample placement (docs/algorithm.md, "Sample placement"); all need --snapping sample
    g.add_argument("--spacing-power", type=float, metavar="P",
                   help="sample j of n at (n + 1) step ((j + 1 + s) / (n + 1))^P, XeGTAO's power-law spacing, "
                        f"P in [0.25, 4] (default {d.spacing_power:g}: the seed's uniform spacing)")
    g.add_argument("--jitter", choices=JITTERS,
                   help=f"the pixel's jitter for every sample, or varied per direction or per step "
                        f"(default {d.jitter})")
    g.add_argument("--depth-mip", choices=DEPTH_MIPS,
                   help=f"nearest: each sample reads the nearest depth over the footprint it stands for "
                        f"(default {d.depth_mip})")
    g.add_argument("--mip-footprint", type=float, metavar="F",
                   help=f"scale of --depth-mip's footprint, (0, 4] (default {d.mip_footprint:g})")
    # the N.V estimator of the HBAO+ lineage (docs/algorithm.md, "The N.V estimator"); all but --estimator
    # need --estimator ndotv
    g.add_argument("--estimator", choices=ESTIMATORS,
                   help=f"the seed's horizon integral, or the HBAO+ lineage's sum of N.V terms (default {d.estimator})")
    g.add_argument("--ndotv-bias", type=float, metavar="B", help=f"HBAO+'s NDotVBias, [0, 1) (default {d.ndotv_bias:g})")
    g.add_argument("--power", type=float, metavar="P",
                   help=f"A ** P, applied last (HBAO+'s PowerExponent), (0, 16] (default {d.power:g})")
    g.add_argument("--march-radius-scale", type=float, metavar="S",
                   help=f"the march's projected radius relative to R_px, (0, 1] (gl_ssao 0.5) "
                        f"(default {d.march_radius_scale:g})")
    g.add_argument("--march-start", choices=MARCH_STARTS,
                   help=f"sample m at (m + 1 + s) step, or at 1 + (m + s) step texels (HBAO+) (default {d.march_start})")
    g.add_argument("--deinterleave", type=integer_arg, choices=DEINTERLEAVES,
                   help=f"4: each pixel marched on the quarter-resolution grid of its layer (default {d.deinterleave})")
    g.add_argument("--small-scale-ao", type=float, metavar="W",
                   help="HBAO+'s SmallScaleAO: the first sample of each direction weighs 2 W, [0, 2] "
                        "(default: every sample weighs 1)")
    g.add_argument("--large-scale-ao", type=float, metavar="W",
                   help=f"HBAO+'s LargeScaleAO, the weight of samples 2..steps, [0, 2]; needs --small-scale-ao "
                        f"(default {d.large_scale_ao:g})")


def add_blur_args(p: argparse.ArgumentParser):
    """The blur's options: one per field of BlurParams, each stored into the field's name."""
    d = BlurParams()
    g = p.add_argument_group("blur (BlurParams; docs/algorithm.md)")
    g.add_argument("--blur-params", metavar="JSON", help="BlurParams JSON file; the options below override it")
    g.add_argument("--no-blur", action="store_true", help="skip the cross bilateral blur")
    g.add_argument("--blur-radius", dest="radius_px", type=integer_arg,
                   help=f"kernel radius in pixels (default {d.radius_px}: {2 * d.radius_px + 1}x{2 * d.radius_px + 1}; the seed's 15x15 is 7)")
    g.add_argument("--sigma-spatial", type=float, help="spatial sigma, pixels (default (radius+1)/2)")
    g.add_argument("--sigma-range", type=float, help=f"range sigma (default {d.sigma_range})")
    g.add_argument("--range-mode", choices=("relative", "absolute"),
                   help=f"sigma-range relative to the centre depth, or in depth units (default {d.range_mode})")
    g.add_argument("--exact-blur", dest="separable", action="store_const", const=False, default=None,
                   help="exact 2-D filter instead of X then Y")
    g.add_argument("--border", choices=BORDERS, help=f"taps outside the image (default {d.border})")
    g.add_argument("--normal-power", type=float, metavar="P",
                   help=f"normal term max(0, n.n')^P, 0 = off (default {d.normal_power}; docs/blur.md)")
    g.add_argument("--range-reference", choices=RANGE_REFERENCES,
                   help="range term against the centre's depth, its tangent plane, or HBAO+'s depth slope "
                        f"(default {d.range_reference}; docs/blur.md)")
    g.add_argument("--upsample", choices=UPSAMPLINGS,
                   help="half resolution: blur with half-res taps (joint), or NVIDIA's nearest-depth upsampling "
                        f"then the full-res blur (default {d.upsample}; docs/blur.md)")
    g.add_argument("--range-profile-scale", type=float, metavar="S",
                   help="HBAO+'s sharpness profile: the range sharpness times S at depth <= near, ramped to 1 at "
                        f"far (default {d.range_profile_scale}: off; docs/blur.md)")
    g.add_argument("--range-profile-near", type=float, metavar="Z",
                   help=f"depth where the profile starts its ramp (default {d.range_profile_near})")
    g.add_argument("--range-profile-far", type=float, metavar="Z",
                   help=f"depth where the profile reaches 1 (default {d.range_profile_far})")


def add_input_args(p: argparse.ArgumentParser, required=True):
    """The inputs of a job (docs/io.md)."""
    g = p.add_argument_group("input (docs/io.md)")
    g.add_argument("--depth", required=required, metavar="FILE[:CHANNEL]",
                   help="depth EXR (or PNG/TIFF for hardware depth); channel found automatically unless given")
    g.add_argument("--depth-encoding", default="linear", choices=DEPTH_ENCODINGS,
                   help="how depth is stored (default linear eye depth)")
    g.add_argument("--near", type=float, help="near plane, for hardware depth")
    g.add_argument("--far", type=float, help="far plane, for hardware depth (inf allowed)")
    g.add_argument("--normals", metavar="FILE[:CHANNELS]",
                   help="normal image; default: the depth file's normals if it has any, else reconstructed")
    g.add_argument("--normal-encoding", choices=NORMAL_ENCODINGS,
                   help="how normals are stored (default eye_gl; world for a Blender multilayer file)")
    g.add_argument("--no-normals", action="store_true", help="ignore normals in the files: reconstruct from depth")
    cam = g.add_mutually_exclusive_group(required=required)
    cam.add_argument("--camera", metavar="CAMERA.json", help="camera file (schema: docs/io.md)")
    cam.add_argument("--fovy", type=float, metavar="DEG", help="symmetric perspective camera, vertical fov")
    cam.add_argument("--ortho-height", type=float, metavar="H", help="orthographic camera showing H units vertically")


def add_precision_args(g):
    g.add_argument("--resolution", choices=("full", "half"), default="full", help="AO resolution (default full)")
    g.add_argument("--float32", action="store_true", help="work in float32 (as GPU ports do) instead of float64")


def add_run_args(p: argparse.ArgumentParser):
    g = p.add_argument_group("run")
    add_precision_args(g)
    g.add_argument("--workers", type=integer_arg, help="threads (default: number of CPUs); the result does not depend on it")
    g.add_argument("--quiet", action="store_true", help="no progress bar, no summary")


# ----------------------------------------------------------------------------- argv -> parameters

@functools.lru_cache(maxsize=None)
def _flags() -> dict:
    """dest -> the flag that sets it, for every estimator and blur option."""
    p = argparse.ArgumentParser(add_help=False)
    add_estimator_args(p)
    add_blur_args(p)
    return {a.dest: a.option_strings[0] for a in p._actions if a.option_strings}


def flag_error(what, e, over) -> CLIError:
    """The one line of a bad estimator or blur option: the flag of the field the message names (the
    params' messages start with the field's name, hbao_ref._validate), when that field was given."""
    flag = next((_flags()[k] for k in over if k in _flags() and re.match(rf"{k}\b", str(e))), None)
    return CLIError(f"{what} parameter{' ' + flag if flag else ''}: {e}")


def _given(args, cls) -> dict:
    """The fields of ``cls`` that ``args`` sets (options not given are None)."""
    return {f.name: getattr(args, f.name) for f in dataclasses.fields(cls) if getattr(args, f.name, None) is not None}


def _read_json(path, what):
    return read_json(path, what=f"{what} JSON file")  # any failure: InputError naming the file (exit 2)


def params_from_args(args) -> HBAOParams:
    """HBAOParams of ``args``: the ``--params`` file or ``--preset`` (or the defaults), then every field given."""
    base = None
    preset = getattr(args, "preset", None)
    if getattr(args, "params", None):
        if preset:
            raise CLIError("--preset and --params cannot be combined: a params file sets every field")
        base = _read_json(args.params, "--params")
    try:
        p = HBAOParams.from_dict(base) if base is not None else HBAOParams()
    except ValueError as e:
        raise CLIError(f"--params {args.params}: {e}") from None
    over = _given(args, HBAOParams)
    try:
        if preset:
            return HBAOParams.preset(preset, **over)
        return p.replace(**over)
    except ValueError as e:
        raise flag_error("estimator", e, over) from None


def blur_from_args(args) -> BlurParams | None:
    """BlurParams of ``args`` (None: ``--no-blur``): the ``--blur-params`` file (or the defaults), then every field given."""
    if args.no_blur:
        if getattr(args, "upsample", None) == "nearest_depth" and getattr(args, "resolution", "full") == "half":
            return BlurParams(radius_px=0, upsample="nearest_depth")  # no blur, only the upsampling rule
        return None
    base = None
    if getattr(args, "blur_params", None):
        base = _read_json(args.blur_params, "--blur-params")
    try:
        b = BlurParams.from_dict(base) if base is not None else BlurParams()
    except ValueError as e:
        raise CLIError(f"--blur-params {args.blur_params}: {e}") from None
    over = _given(args, BlurParams)
    try:
        return b.replace(**over)
    except ValueError as e:
        raise flag_error("blur", e, over) from None


def param_files(args) -> list[tuple[str, str]]:
    """``(option, path)`` of the parameter files ``args`` names (read: no output may replace them)."""
    return [(opt, v) for opt, v in (("--params", getattr(args, "params", None)),
                                    ("--blur-params", getattr(args, "blur_params", None))) if v]


def job_from_args(args, **outputs) -> AOJob:
    """The :class:`~hbao_ref.jobs.AOJob` of ``ao``'s (or ``batch``'s) input, estimator, blur and run options;
    ``outputs``: ``output=``, ``png=``, ``dump_stages=`` (paths, or frame patterns for ``batch``)."""
    return AOJob(depth=args.depth, normals=args.normals, no_normals=args.no_normals, camera=args.camera,
                 fovy=args.fovy, ortho_height=args.ortho_height, depth_encoding=args.depth_encoding,
                 near=args.near, far=args.far, normal_encoding=args.normal_encoding,
                 params=params_from_args(args), blur=blur_from_args(args), resolution=args.resolution,
                 dtype="float32" if args.float32 else "float64", **outputs)
