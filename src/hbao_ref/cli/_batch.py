"""``hbao-ref batch``: argv -> one :class:`hbao_ref.jobs.AOJob` of frame patterns ->
:func:`hbao_ref.batch.run_job_batch`, which runs it once per frame on Dask (docs/batch.md).
"""

from __future__ import annotations

import sys

from .._batch_frames import ranges
from ..batch import INSTALL_HINT, MANIFEST_NAME, SCHEDULER_TIMEOUT, run_job_batch
from ..parallel import MAX_WORKERS
from ._args import (EXIT_BAD_INPUT, EXIT_OK, CLIError, add_blur_args, add_estimator_args, add_input_args,
                    add_precision_args, job_from_args)

__all__ = ["add_batch_arguments", "cmd_batch"]


def add_batch_arguments(p) -> None:
    """The ``hbao-ref batch`` options: ``ao``'s input, estimator and blur options, then the batch's own."""
    add_input_args(p)
    add_estimator_args(p)
    add_blur_args(p)
    g = p.add_argument_group("run")
    add_precision_args(g)
    g.add_argument("--frames", metavar="FIRST-LAST",
                   help="frames to compute (default: every frame whose depth file exists)")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler, e.g. tcp://host:8786 (default: start a local cluster)")
    g.add_argument("--scheduler-timeout", type=float, default=SCHEDULER_TIMEOUT, metavar="SECONDS",
                   help=f"with --scheduler: how long to wait for it to answer and for its first worker "
                        f"(default {SCHEDULER_TIMEOUT:g})")
    g.add_argument("--workers", type=int,
                   help=f"worker processes of the local cluster, 1 to {MAX_WORKERS} (default: number of CPUs)")
    g.add_argument("--threads", type=int, default=1,
                   help=f"threads per frame (ao --workers), 1 to {MAX_WORKERS}; default 1")
    g.add_argument("--manifest", metavar="FILE",
                   help=f"manifest file (default OUTPUT_DIR/{MANIFEST_NAME}); its directory is made if missing")
    g.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    g = p.add_argument_group("output (directories are made if missing)")
    g.add_argument("-o", "--output", required=True, metavar="PATTERN", help="AO EXR per frame, e.g. ao.####.exr")
    g.add_argument("--png", metavar="PATTERN", help="8-bit PNG preview per frame")


def cmd_batch(args) -> int:
    """``hbao-ref batch``: exit 0 when every frame was written (or unchanged), 2 when any failed."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise CLIError(f"hbao-ref batch needs Dask's distributed: {INSTALL_HINT}") from None
    job = job_from_args(args, output=args.output, png=args.png)
    if args.scheduler is not None and args.workers is not None:
        raise CLIError("--workers starts a local cluster; with --scheduler the cluster's workers are used")
    for opt, v in (("--workers", args.workers), ("--threads", args.threads)):
        if v is not None and not 1 <= v <= MAX_WORKERS:
            raise CLIError(f"{opt} must be an integer in [1, {MAX_WORKERS}], got {v}")
    if not args.scheduler_timeout > 0 or args.scheduler_timeout > 86400:
        raise CLIError(f"--scheduler-timeout must be in (0, 86400] seconds, got {args.scheduler_timeout:g}")

    def failed(r):
        print(f"hbao-ref batch: frame {r.frame}: {r.error}", file=sys.stderr)

    report = run_job_batch(job, frames=args.frames, threads=args.threads, manifest=args.manifest,
                           scheduler=args.scheduler, workers=args.workers, progress=not args.quiet,
                           on_failure=failed, scheduler_timeout=args.scheduler_timeout,
                           inputs=[p for p in (args.params, args.blur_params) if p is not None])
    if report.missing:  # one line, however many
        n = len(report.missing)
        print(f"hbao-ref batch: {n} frame{'s' * (n != 1)} without a depth file ({args.depth}): "
              f"{ranges(report.missing)}", file=sys.stderr)
    if not args.quiet:  # the per-frame report
        for r in report.frames:
            if r.status == "missing":
                continue
            where = f" on {r.worker}" if r.worker else ""
            detail = f"  {r.seconds:.2f} s{where}" if r.status == "written" else ""
            print(f"  frame {r.frame:>6}  {r.status:<8} {r.outputs[0]}{detail}"
                  + (f"  ({r.error})" if r.error else ""))
    if report.failed:
        print(f"hbao-ref batch: {report.summary()}", file=sys.stderr)
    elif not args.quiet:
        print(f"hbao-ref batch: {report.summary()}")
    return EXIT_OK if report.ok else EXIT_BAD_INPUT
