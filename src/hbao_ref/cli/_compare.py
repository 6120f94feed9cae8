"""``hbao-ref compare``: a port's output against the reference, with an exit status (0 within tolerance,
1 beyond, 2 bad input). The comparing itself is :mod:`hbao_ref.comparison` and
:mod:`hbao_ref.comparison_stages`; tolerances: docs/tolerances.md; conventions: docs/conventions.md.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from ..comparison_stages import Recompute, compare_files, compare_stages
from ..io import InputError, atomic_write, output_transaction, parse_spec
from ..stages_io import INDEX_NAME
from ._args import EXIT_BAD_INPUT

__all__ = ["add_compare_arguments", "run_compare", "cmd_compare"]


def add_compare_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``hbao-ref compare`` to ``parser`` (a sub-command parser)."""
    parser.add_argument("candidate", metavar="CANDIDATE",
                        help="the port's output: EXR (FILE:CHANNEL allowed), PNG or TIFF; or a stage-dump directory")
    parser.add_argument("reference", metavar="REFERENCE", nargs="?",
                        help="the reference image (or stage-dump directory); omit with --recompute/--depth")
    g = parser.add_argument_group("pass rule")
    g.add_argument("--tolerance", type=float, default=None, metavar="T",
                   help="largest acceptable absolute error per pixel (default 1e-3; stage dumps: each stage's "
                        "own, docs/tolerances.md)")
    g.add_argument("--max-fraction", type=float, default=None, metavar="F",
                   help="fraction of pixels allowed beyond the tolerance (default 0; stage dumps: each stage's own)")
    g.add_argument("--mask", metavar="MASK", help="image, nonzero where pixels are compared")
    g.add_argument("--all-pixels", action="store_true",
                   help="judge every pixel, background included (default: the foreground, where the depth or "
                        "the reference's stage dump tells it; the report gives both)")
    o = parser.add_argument_group("report")
    o.add_argument("--heatmap", metavar="OUT.png", help="write a difference heat map (PNG)")
    o.add_argument("--worst", type=int, default=10, metavar="K", help="list the K worst pixels (default 10)")
    o.add_argument("--json", metavar="OUT.json", dest="json_out", help="also write the report as JSON")
    o.add_argument("--quiet", action="store_true", help="print nothing; the exit status says it")
    r = parser.add_argument_group("recompute the reference instead of reading it")
    r.add_argument("--recompute", metavar="CASE_DIR",
                   help="a golden case directory (data/golden/<case>) holding inputs and parameters")
    r.add_argument("--depth", metavar="FILE[:CH]", help="linear depth (with --camera)")
    r.add_argument("--camera", metavar="CAMERA.json")
    r.add_argument("--normals", metavar="FILE[:CH]", help="eye-space normals (default: reconstructed)")
    r.add_argument("--params", metavar="PARAMS.json", help="HBAOParams JSON (default: defaults)")
    r.add_argument("--blur", metavar="BLUR.json", help="BlurParams JSON (default: no blur)")
    r.add_argument("--resolution", choices=("full", "half"), default=None, help="default full (a case: its own)")
    r.add_argument("--stage", default="blurred_ao", metavar="NAME",
                   help="stage compared with (docs/stages.md; default blurred_ao, the final image; raw_ao: before blur)")


def _recompute_from_args(args):
    direct = [a for a in ("depth", "camera", "normals", "params", "blur") if getattr(args, a, None)]
    if args.recompute and direct:
        raise InputError(f"--recompute CASE_DIR cannot be combined with --{', --'.join(direct)}")
    if args.recompute:
        rc = Recompute.from_case(args.recompute)
        if args.resolution:
            rc = Recompute(**{**rc.__dict__, "resolution": args.resolution})
        return rc
    if direct:
        if not args.depth or not args.camera:
            raise InputError("recomputing needs at least --depth and --camera")
        return Recompute(depth=args.depth, camera=args.camera, params=args.params, normals=args.normals,
                         blur=args.blur, resolution=args.resolution or "full")
    return None


def _compare_inputs(args, rc) -> list[tuple[str, object]]:
    """``(option, path)`` of everything ``compare`` reads: no report may overwrite one of them."""
    out = [("CANDIDATE", args.candidate), ("REFERENCE", args.reference), ("--mask", args.mask),
           ("--recompute", args.recompute)]
    if rc is not None:
        out += [(f"--{k}", getattr(rc, k)) for k in ("depth", "camera", "normals", "params", "blur", "noise")]
    return [(opt, parse_spec(v)[0] if isinstance(v, str) else v) for opt, v in out
            if isinstance(v, (str, os.PathLike))]


def run_compare(args) -> int:
    """Run ``hbao-ref compare`` for parsed ``args``; returns the exit status (0 pass, 1 fail, 2 bad input).

    The reports (``--heatmap``, ``--json``) are the outputs of one transaction
    (:func:`hbao_ref.io.output_transaction`): validated first (neither may be an input or the
    other), written together, all or nothing.
    """
    try:
        with output_transaction() as tx:
            rep = _run_compare(args, tx)
    except (InputError, ValueError, OSError) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"hbao-ref compare: error: {msg}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not args.quiet:
        print(rep.format())
    return rep.exit_code


def _run_compare(args, tx):
    rc = _recompute_from_args(args)
    for opt, path in _compare_inputs(args, rc):
        tx.add_input(path, what=opt)
    if args.heatmap:
        tx.output(args.heatmap, what="--heatmap")
    if args.json_out:
        tx.output(args.json_out, what="--json")
    if rc is not None and args.reference:
        raise InputError("give either REFERENCE or --recompute/--depth, not both")
    if rc is None and not args.reference:
        raise InputError("give a REFERENCE file, or --recompute CASE_DIR, or --depth/--camera/--params")
    cand_dir = Path(args.candidate).is_dir()
    if cand_dir:
        if rc is not None or not args.reference or not Path(args.reference).is_dir():
            raise InputError("a stage-dump directory is compared with another stage-dump directory")
        if not (Path(args.candidate) / INDEX_NAME).is_file():
            raise InputError(f"'{args.candidate}': not a stage dump (no {INDEX_NAME})")
        rep = compare_stages(args.candidate, args.reference, tolerance=args.tolerance,
                             max_fraction=args.max_fraction, worst=args.worst)
        if args.json_out:
            _write_json(args.json_out, rep.to_dict())
    else:
        kw = dict(tolerance=1e-3 if args.tolerance is None else args.tolerance,
                  max_fraction=0.0 if args.max_fraction is None else args.max_fraction, mask=args.mask,
                  region="all" if args.all_pixels else "foreground", heatmap=args.heatmap, worst=args.worst)
        if rc is not None:
            rep = compare_files(args.candidate, recompute=rc, output=args.stage, **kw)
        else:
            rep = compare_files(args.candidate, reference_path=args.reference, **kw)
        if args.json_out:
            _write_json(args.json_out, rep.to_dict())
    return rep


def _write_json(path, obj):

    text = json.dumps(obj, indent=2) + "\n"

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)

    atomic_write(path, write, "JSON report")


def cmd_compare(args) -> int:
    return run_compare(args)

