"""``hbao-ref ao`` (argv -> :class:`hbao_ref.jobs.AOJob` -> :func:`hbao_ref.jobs.run_ao_job`) and
``hbao-ref demo`` (a bundled scene through the same writer). Conventions: docs/conventions.md.
"""

from __future__ import annotations

import json
import math

import numpy as np

from ..io import output_transaction, write_png
from ..jobs import AOResult, run_ao_job, write_ao_outputs
from ..scenes import SEED_SCALE_SCENES, data_dir, load_scene
from ._args import EXIT_OK, CLIError, blur_from_args, job_from_args, param_files, params_from_args

#: AO radius of ``hbao-ref demo`` unless given, for a scene without committed truths (``synthetic``);
#: a bundled scene's default is the radius of its truths (``data/<scene>/converged_b30.json``).
DEMO_RADIUS = 0.5

#: ... and for a seed-scale scene without them: R_px of tens of pixels at 1600 x 1200 (data/README.md).
SEED_SCALE_RADIUS = 0.1

#: The scene of ``hbao-ref demo``: the bunny at the seed's 1600 x 1200, where the 15 x 15 blur covers
#: 1 % of the width as in the seed, not 5 % as at 320 x 240.
DEMO_SCENE = "bunny_1600"

#: The DX10 SDK's host contrast (``m_Contrast = 1.4`` in HorizonBasedAOEngine.cpp), which its
#: ``UpdateContrast`` uploads as ``m_Contrast / (1 - sin(m_AngleBias))``: how the SDK displays AO.
SDK_HOST_CONTRAST = 1.4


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
    """``hbao-ref demo``: a bundled scene, its EXR and a PNG with the SDK's display contrast."""
    with output_transaction() as tx:
        out = tx.output_dir(args.outdir, what="--outdir")  # made if missing; removed again if the run fails
        exr, png = out / f"{args.scene}_ao.exr", out / f"{args.scene}_ao.png"
        tx.output(exr, what="--outdir EXR")
        tx.output(png, what="--outdir PNG")
        for opt, path in param_files(args):
            tx.add_input(path, what=opt)
        params = params_from_args(args)
        if args.radius is None and not getattr(args, "params", None):
            params = params.replace(radius=demo_radius(args.scene))
        k = png_contrast(args.png_contrast, params)
        blur = blur_from_args(args)
        depth, cam, normals = load_scene(args.scene)
        ao = write_ao_outputs(depth, cam, params, output=exr, normals=normals, blur=blur, resolution=args.resolution,
                              dtype=np.float32 if args.float32 else np.float64, workers=args.workers,
                              progress=not args.quiet)
        write_png(png, np.clip(1.0 - k * (1.0 - ao), 0.0, 1.0))
    summary(args, AOResult(ao, depth, cam, params, (exr, png)), [exr, png])
    if not args.quiet:
        print(f"hbao-ref: radius {params.radius:g}; the PNG shows clamp(1 - {k:.3g} (1 - A), 0, 1), the EXR A itself")
    return EXIT_OK


def demo_radius(scene: str) -> float:
    """The radius of ``scene``'s committed truths (what the benchmark uses), else :data:`DEMO_RADIUS`."""
    root = data_dir()
    f = None if root is None or scene == "synthetic" else root / scene / "converged_b30.json"
    if f is not None and f.is_file():
        try:
            return float(json.loads(f.read_text(encoding="utf-8"))["radius"])
        except (ValueError, KeyError, TypeError, OSError):
            pass
    return SEED_SCALE_RADIUS if scene in SEED_SCALE_SCENES else DEMO_RADIUS


def png_contrast(value, params) -> float:
    """The demo PNG's display contrast: ``value``, else the SDK's ``1.4 / (1 - sin bias)`` (or 1, see --help)."""
    if value is not None:
        if not (math.isfinite(value) and value > 0):
            raise CLIError(f"--png-contrast must be a finite number > 0, got {value}")
        return float(value)
    if params.contrast != 1.0:
        return 1.0
    return SDK_HOST_CONTRAST / (1.0 - math.sin(math.radians(params.angle_bias_deg)))
