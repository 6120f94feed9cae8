"""``hbao-ref ao`` (argv -> :class:`hbao_ref.jobs.AOJob` -> :func:`hbao_ref.jobs.run_ao_job`) and
``hbao-ref demo`` (a bundled scene through the same writer). Conventions: docs/conventions.md.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .. import demo as _demo
from ..io import output_transaction
from ..jobs import AOResult, run_ao_job
from ..params import HBAOParams
from ._args import EXIT_OK, CLIError, blur_from_args, flag_error, job_from_args, param_files, params_from_args

#: The scene of ``hbao-ref demo`` and the SDK's display contrast: :mod:`hbao_ref.demo`'s.
DEMO_SCENE, SDK_HOST_CONTRAST = _demo.DEMO_SCENE, _demo.SDK_HOST_CONTRAST


def summary(args, result: AOResult, outputs) -> None:
    """The one summary line: size, the mean accessibility over the foreground (the params' rule, with
    their ``background_depth``), the files written."""
    if args.quiet:
        return
    ao = result.ao
    print(f"hbao-ref: {ao.shape[1]}x{ao.shape[0]} px, mean accessibility {result.mean_accessibility:.4f} over "
          f"{int(result.foreground.sum())} foreground px; wrote {', '.join(map(str, outputs))}")


def cmd_ao(args) -> int:
    """``hbao-ref ao``: one job, all or nothing (docs/stability.md, "The file contract")."""
    job = job_from_args(args, output=args.output, png=args.png, dump_stages=args.dump_stages)
    with output_transaction() as tx:
        for opt, path in param_files(args):
            tx.add_input(path, what=opt)
        result = run_ao_job(job, workers=args.workers, progress=not args.quiet, transaction=tx)
    summary(args, result, result.outputs)
    return EXIT_OK


def cmd_demo(args) -> int:
    """``hbao-ref demo``: :func:`hbao_ref.demo.run_demo` on a bundled scene (its EXR, the PNG with the
    SDK's display contrast, the contact sheet), all or nothing; the summary line as ``ao``'s."""
    params = demo_params_from_args(args)
    k = png_contrast(args.png_contrast, params)
    blur = blur_from_args(args)
    with output_transaction() as tx:
        for opt, path in param_files(args):
            tx.add_input(path, what=opt)
        r = _demo.run_demo(args.outdir, scene=args.scene, params=params, blur=blur, resolution=args.resolution,
                           dtype=np.float32 if args.float32 else np.float64, workers=args.workers,
                           png_contrast=k, progress=not args.quiet, outdir_name="--outdir")
    if not args.quiet:
        h, w = r.ao.shape
        print(f"hbao-ref: {w}x{h} px, mean accessibility {r.mean_accessibility:.4f} over {r.foreground_pixels} "
              f"foreground px; wrote {', '.join(map(str, r.outputs))}")
        print(f"hbao-ref: radius {params.radius:g}, angle bias {params.angle_bias_deg:g} deg; the PNG and the sheet "
              f"show clamp(1 - {k:.3g} (1 - A), 0, 1), the EXR A itself")
    return EXIT_OK


def demo_params_from_args(args) -> HBAOParams:
    """The demo's estimator settings: :func:`hbao_ref.demo.demo_params` of the scene, then every flag given;
    a ``--params`` file or a ``--preset`` replaces them (keeping the scene's radius unless one is given)."""
    base = _demo.demo_params(args.scene)
    if getattr(args, "params", None) or getattr(args, "preset", None):
        p = params_from_args(args)
        if args.radius is None and not getattr(args, "params", None):
            p = p.replace(radius=base.radius)
        return p
    over = {f.name: getattr(args, f.name) for f in dataclasses.fields(HBAOParams)
            if getattr(args, f.name, None) is not None}
    try:
        return base.replace(**over)
    except ValueError as e:
        raise flag_error("estimator", e, over) from None


def demo_radius(scene: str) -> float:
    """The demo's default radius on ``scene`` (:func:`hbao_ref.demo.demo_params`)."""
    return _demo.demo_params(scene).radius


def png_contrast(value, params) -> float:
    """The demo PNG's display contrast: ``value``, else the SDK's ``1.4 / (1 - sin bias)`` (or 1, see --help)."""
    if value is not None:
        if not (math.isfinite(value) and value > 0):
            raise CLIError(f"--png-contrast must be a finite number > 0, got {value}")
        return float(value)
    return _demo.display_contrast(params)
