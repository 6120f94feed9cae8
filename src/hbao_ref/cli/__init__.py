"""The ``hbao-ref`` command line (also ``python -m hbao_ref``): argv -> a job -> a library call.

Subcommands:

* ``hbao-ref ao``      depth (+ normals) EXR in, AO EXR (+ PNG) out: one :class:`hbao_ref.jobs.AOJob`,
  run by :func:`hbao_ref.jobs.run_ao_job`;
* ``hbao-ref demo``    the whole pipeline on a bundled scene;
* ``hbao-ref compare`` a port's output against the reference, with an exit code (:func:`add_compare_arguments`,
  :func:`run_compare`; the comparing itself is :mod:`hbao_ref.comparison` and :mod:`hbao_ref.comparison_stages`);
* ``hbao-ref batch``   ``ao`` over frame sequences on Dask's distributed, resumable: the same job, once per
  frame (:func:`hbao_ref.batch.run_job_batch`; docs/batch.md).

This package is the top layer: the library never imports it. Its modules: ``_args`` (the options,
argv -> parameters -> job), ``_ao`` (``ao``, ``demo``), ``_compare``, ``_batch``.

Exit codes (docs/stability.md, "The parameter contract"): 0 success (compare:
within tolerance), 1 compare beyond tolerance, 2 bad input (one line on
standard error naming the file, channel, option or parameter; no traceback, no
output file; argparse's own errors included), 3 an internal error (a bug: one
line naming the exception; ``HBAO_REF_TRACEBACK=1`` prints the traceback too),
130 interrupted. No crash exits 1. Conventions: docs/conventions.md; file
formats: docs/io.md.
"""

from __future__ import annotations

import argparse
import os
import sys

from .. import __version__
from ..scenes import SCENES, SEED_SCALE_SCENES, data_dir, load_scene  # noqa: F401  (hbao_ref.cli.load_scene)
from ._ao import DEMO_SCENE, SDK_HOST_CONTRAST, cmd_ao, cmd_demo  # noqa: F401
from ._ao import demo_radius as _demo_radius  # noqa: F401
from ._args import (EXIT_BAD_INPUT, EXIT_BEYOND, EXIT_INTERNAL, EXIT_OK, CLIError, Parser,  # noqa: F401
                    add_blur_args, add_estimator_args, add_input_args, add_run_args, job_from_args)
from ._args import blur_from_args as _blur_from_args  # noqa: F401
from ._args import params_from_args as _params_from_args  # noqa: F401
from ._batch import add_batch_arguments, cmd_batch
from ._compare import add_compare_arguments, cmd_compare, run_compare  # noqa: F401


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="hbao-ref",
        description="Reference horizon-based ambient occlusion (HBAO). Output is accessibility in [0, 1], "
                    "1 = unoccluded (docs/conventions.md).",
        epilog="Exit codes: 0 ok, 1 compare beyond tolerance, 2 bad input, 3 internal error.")
    p.add_argument("--version", action="version", version=f"hbao-ref {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    ao = sub.add_parser("ao", help="AO of a depth (and normal) image", description=(
        "Compute AO from a depth EXR (and normals) and write a float32 grey EXR (channel Y) and a PNG preview. "
        "A Blender multilayer EXR given as --depth supplies its own normals (world-space: the camera file's "
        "camera_to_world converts them). The outputs' directories must exist."))
    add_input_args(ao)
    add_estimator_args(ao)
    add_blur_args(ao)
    add_run_args(ao)
    g = ao.add_argument_group("output (into existing directories)")
    g.add_argument("-o", "--output", required=True, metavar="OUT.exr", help="AO EXR to write")
    g.add_argument("--png", metavar="OUT.png", help="8-bit PNG preview to write")
    g.add_argument("--dump-stages", metavar="DIR", help="write every intermediate stage (docs/stages.md) into DIR")

    demo = sub.add_parser("demo", help="run the whole pipeline on a bundled scene", description=(
        "Run estimator + blur on a bundled scene and write OUTDIR/<scene>_ao.exr (the accessibility), .png "
        "(shown with the SDK's display contrast, docs/io.md) and <scene>_sheet.png, a contact sheet: raw, "
        "blurred, half resolution, converged and ray-traced, each with its RMSE against converged and its "
        "time (hbao_ref.demo). The default scene, bunny (320 x 240), ships in the package; 'synthetic' is "
        "generated; the others need the repository's data/ (or HBAO_REF_DATA). Defaults: 6 x 6, angle bias 0, "
        "the radius of the scene's committed truths (bunny: 0.25), 0.5 for synthetic."))
    demo.add_argument("--scene", choices=SCENES + SEED_SCALE_SCENES, default=DEMO_SCENE,
                      help=f"bundled scene (default {DEMO_SCENE}: the Stanford bunny in a corner, 320 x 240)")
    demo.add_argument("-o", "--outdir", default="out", help="output directory (default ./out; made if missing)")
    demo.add_argument("--png-contrast", type=float, metavar="K",
                      help="the PNG shows clamp(1 - K (1 - A), 0, 1); default: the DX10 SDK's display contrast "
                           f"{SDK_HOST_CONTRAST} / (1 - sin(angle bias)), 1.4 at the demo's 0, or 1 when the params "
                           "set a contrast of their own; 1: the accessibility itself")
    add_estimator_args(demo)
    add_blur_args(demo)
    add_run_args(demo)

    cmp_ = sub.add_parser("compare", help="compare a port's AO with the reference", description=(
        "Compare a candidate AO EXR with a reference EXR (or with the reference recomputed from inputs). "
        "Exit 0 within tolerance, 1 beyond, 2 on bad input. Tolerances: docs/tolerances.md."))
    add_compare_arguments(cmp_)

    batch = sub.add_parser("batch", help="ao over a frame sequence on a Dask cluster, resumable", description=(
        "Run 'hbao-ref ao' on every frame of a sequence (patterns ####, %%04d), on Dask's distributed: a local "
        "cluster of worker processes, or --scheduler tcp://host:8786. Each frame equals 'hbao-ref ao' on it with "
        "the same options. Finished frames are recorded in a manifest and skipped when re-run unchanged. The "
        "directories of the outputs and the manifest are made if missing. "
        "Exit 0 when every frame was written, 2 when any failed (named). docs/batch.md."))
    add_batch_arguments(batch)
    return p


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text if text else type(e).__name__


def main(argv=None) -> int:
    """Run the command line; returns the exit code (see the module docstring). Never raises."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version (0) and usage errors (2, one line: Parser.error)
        return e.code if isinstance(e.code, int) else EXIT_BAD_INPUT
    if args.command is None:
        print("hbao-ref: error: a command is required: ao, demo or compare (see hbao-ref --help)", file=sys.stderr)
        return EXIT_BAD_INPUT
    # looked up here, at the call, so that a test may replace a command
    commands = {"ao": cmd_ao, "demo": cmd_demo, "compare": cmd_compare, "batch": cmd_batch}
    where = f"hbao-ref {args.command}"
    try:
        return commands[args.command](args)
    except (CLIError, ValueError) as e:  # io.InputError is a ValueError
        print(f"{where}: error: {_one_line(e)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except MemoryError:
        print(f"{where}: error: not enough memory for this image (try --resolution half or --float32)",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"{where}: interrupted", file=sys.stderr)
        return 130
    except OSError as e:  # the operating system refused a file (its name is in the message)
        print(f"{where}: error: {_one_line(e)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as e:  # a bug: never exit 1 (reserved for compare), never a traceback unless asked
        if os.environ.get("HBAO_REF_TRACEBACK"):
            import traceback

            traceback.print_exc()
        print(f"{where}: internal error: {type(e).__name__}: {_one_line(e)[:300]} "
              "(a bug; HBAO_REF_TRACEBACK=1 shows where)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
