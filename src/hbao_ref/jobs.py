"""One AO run as a value: :class:`AOJob` (files in, a whole ``HBAOParams`` and ``BlurParams``, files out)
and :func:`run_ao_job`, which reads the inputs, computes and writes the outputs.

``hbao-ref ao`` turns its arguments into one job and runs it; ``hbao-ref batch`` runs one job per
frame on a Dask worker (:mod:`hbao_ref.batch`), sent there as the job's JSON
(:meth:`AOJob.to_json`), so that a frame is what ``ao`` writes for it with the same options: the
job carries every field of both parameter objects, and nothing between the command line and the
frame lists them. The batch manifest's key hashes the same JSON.

* **Inputs** (:func:`read_job_inputs`): the camera from a camera file, or from a field of view (or
  an orthographic height) and the depth image's size; the depth in its encoding, with the near and
  far planes of hardware depth from the options or the camera file; the normals from
  ``normals``, else from the depth file when it holds some (a Blender multilayer EXR holds
  world-space ``<layer>.Normal``, converted with the camera file's ``camera_to_world``), else
  reconstructed from depth (``no_normals`` forces that).
* **Outputs** (:func:`write_ao_outputs`): the AO EXR (channel ``Y``, float32), an optional 8-bit
  PNG of ``clip(A, 0, 1)`` and an optional stage dump (docs/stages.md), written in one output
  transaction (:func:`hbao_ref.io.output_transaction`): all or nothing, no output may be an input.
  The directories of the outputs must exist, as for ``cp``: a single named file is never given a
  new directory (``hbao-ref batch`` creates the directories of its frame patterns; docs/batch.md).

Every failure caused by a file or a parameter raises :class:`hbao_ref.io.InputError` (a
``ValueError``) naming it, with the command line's option names. File formats: docs/io.md;
conventions: docs/conventions.md.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

from .camera import Camera
from .geometry import background_mask
from .io import (DEPTH_ENCODINGS, NORMAL_ENCODINGS, InputError, exr_names_quiet, find_normal_channels, load_camera,
                 output_transaction, parse_spec, read_depth, read_image, read_normals, write_ao_exr, write_png)
from .io.exr import AmbiguousChannels
from .params import BlurParams, HBAOParams
from .pipeline import RESOLUTIONS, render

__all__ = ["AOJob", "AOResult", "DTYPES", "run_ao_job", "read_job_inputs", "write_ao_outputs"]

#: The working precisions of a job (``AOJob.dtype``): float64, or float32 as GPU ports compute.
DTYPES = ("float64", "float32")


def _path(role: str, what: str, *, spec: bool = False, directory: bool = False):
    """A file field of :class:`AOJob`: ``role`` "input" or "output", ``what`` its name in messages (the
    command line's option), ``spec``: a ``FILE[:CHANNEL]`` spec (docs/io.md), ``directory``: a directory."""
    return field(default=None, metadata={"role": role, "what": what, "spec": spec, "directory": directory})


@dataclass(frozen=True, kw_only=True)
class AOJob:
    """Everything one AO run reads, computes with and writes (``hbao-ref ao``'s options, as values).

    Attributes
    ----------
    depth : str
        Depth spec ``FILE[:CHANNEL]`` (EXR, or PNG/TIFF for hardware depth; docs/io.md).
    output : str or None
        The AO EXR to write (``None``: a job that only reads, :func:`read_job_inputs`).
    png : str or None
        An 8-bit PNG preview of ``clip(A, 0, 1)`` to write.
    dump_stages : str or None
        A directory to write every stage into (docs/stages.md).
    normals : str or None
        Normals spec; ``None``: the depth file's normals if it has any, else reconstructed.
    no_normals : bool
        Ignore normals in the files: reconstruct them from depth.
    camera : str or None
        Camera JSON file (docs/io.md). Exactly one of ``camera``, ``fovy`` (a symmetric perspective
        camera's vertical field of view, degrees) and ``ortho_height`` (an orthographic camera
        showing that many units vertically); the last two take their size from the depth image.
    depth_encoding : str
        How depth is stored (:data:`hbao_ref.io.DEPTH_ENCODINGS`); ``near`` and ``far`` are the
        planes of hardware depth (default: the camera file's).
    normal_encoding : str or None
        How normals are stored (:data:`hbao_ref.io.NORMAL_ENCODINGS`); ``None``: ``eye_gl``, or
        ``world`` for a Blender multilayer file's own normals.
    params : HBAOParams
    blur : BlurParams or None
        ``None``: no blur.
    resolution : {"full", "half"}
    dtype : {"float64", "float32"}

    Every field is keyword-only; a job is frozen (:meth:`replace` makes a changed copy) and
    serialises with every field (:meth:`to_json`, :meth:`from_json`). Conventions:
    docs/conventions.md.

    >>> job = AOJob(depth="render.exr", camera="camera.json", output="ao.exr",
    ...             params=HBAOParams(radius=0.25, contrast=2.0))
    >>> AOJob.from_json(job.to_json()) == job
    True
    >>> job.inputs
    (('--depth', 'render.exr'), ('--camera', 'camera.json'))
    """

    depth: str = _path("input", "--depth", spec=True)
    output: str = _path("output", "--output")
    png: str | None = _path("output", "--png")
    dump_stages: str | None = _path("output", "--dump-stages", directory=True)
    normals: str | None = _path("input", "--normals", spec=True)
    no_normals: bool = False
    camera: str | None = _path("input", "--camera")
    fovy: float | None = None
    ortho_height: float | None = None
    depth_encoding: str = "linear"
    near: float | None = None
    far: float | None = None
    normal_encoding: str | None = None
    params: HBAOParams = field(default_factory=HBAOParams)
    blur: BlurParams | None = field(default_factory=BlurParams)
    resolution: str = "full"
    dtype: str = "float64"

    def __post_init__(self):
        from . import _validate as v

        for f in dataclasses.fields(self):
            x = getattr(self, f.name)
            if "role" in f.metadata and x is not None:
                if not isinstance(x, (str, os.PathLike)) or not os.fspath(x):
                    raise ValueError(f"{f.name} must be a file name, got {x!r}")
                object.__setattr__(self, f.name, os.fspath(x))
        if self.depth is None:
            raise ValueError("an AOJob needs a depth file")
        if sum(x is not None for x in (self.camera, self.fovy, self.ortho_height)) != 1:
            raise ValueError("give exactly one of camera, fovy, ortho_height")
        # fovy, ortho_height, near and far are checked where they are used (the camera, the depth
        # encoding), whose messages name them
        object.__setattr__(self, "no_normals", v.boolean("no_normals", self.no_normals))
        v.choice("depth_encoding", self.depth_encoding, DEPTH_ENCODINGS)
        if self.normal_encoding is not None:
            v.choice("normal_encoding", self.normal_encoding, NORMAL_ENCODINGS)
        v.choice("resolution", self.resolution, RESOLUTIONS)
        v.choice("dtype", self.dtype, DTYPES)
        if not isinstance(self.params, HBAOParams):
            raise ValueError(f"params must be an HBAOParams, got {type(self.params).__name__}")
        if self.blur is not None and not isinstance(self.blur, BlurParams):
            raise ValueError(f"blur must be a BlurParams or None, got {type(self.blur).__name__}")

    # ------------------------------------------------------------------ files

    def _files(self, role, *, directories=False):
        out = []
        for f in dataclasses.fields(self):
            x = getattr(self, f.name)
            if f.metadata.get("role") == role and x is not None:
                entry = (f.metadata["what"], str(parse_spec(x)[0]) if f.metadata["spec"] else x)
                out.append((*entry, f.metadata["directory"]) if directories else entry)
        return tuple(out)

    @property
    def inputs(self) -> tuple:
        """``(option, path)`` of every file the job reads (a spec's ``:CHANNEL`` taken off)."""
        return self._files("input")

    @property
    def outputs(self) -> tuple:
        """``(option, path)`` of every file (or directory) the job writes."""
        return self._files("output")

    def map_paths(self, fn, *, role: str | None = None) -> "AOJob":
        """A copy with ``fn(path)`` for every file field that is set (only the inputs or the outputs
        with ``role="input"`` / ``"output"``), e.g. a frame number put into each pattern."""
        changes = {f.name: fn(getattr(self, f.name)) for f in dataclasses.fields(self)
                   if "role" in f.metadata and getattr(self, f.name) is not None
                   and role in (None, f.metadata["role"])}
        return dataclasses.replace(self, **changes)

    def replace(self, **changes) -> "AOJob":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ JSON

    def to_dict(self) -> dict:
        """Every field: the parameters as their own ``to_dict`` (:meth:`HBAOParams.to_json`'s object),
        infinities as ``"inf"``, as JSON has none."""
        d = {}
        for f in dataclasses.fields(self):
            x = getattr(self, f.name)
            if hasattr(x, "to_dict"):
                x = x.to_dict()
            elif isinstance(x, float) and math.isinf(x):
                x = "inf" if x > 0 else "-inf"
            d[f.name] = x
        return d

    def to_json(self) -> str:
        """The job as JSON, every field, keys sorted: equal jobs give equal text."""
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> "AOJob":
        if not isinstance(d, dict):
            raise ValueError(f"AOJob expects a JSON object, got {type(d).__name__}")
        fields = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - set(fields))
        if unknown:
            raise ValueError(f"AOJob: unknown field(s) {', '.join(unknown)}")
        kw = {}
        for k, x in d.items():
            f = fields[k]
            default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
            if hasattr(default, "from_dict") and x is not None:
                x = type(default).from_dict(x)
            elif "float" in str(f.type) and x in ("inf", "-inf"):
                x = float(x)
            kw[k] = x
        return cls(**kw)

    @classmethod
    def from_json(cls, text: str) -> "AOJob":
        return cls.from_dict(json.loads(text))


@dataclass(frozen=True)
class AOResult:
    """What :func:`run_ao_job` computed: the accessibility ``ao`` (H, W), the linear ``depth`` it was
    computed from, the ``camera`` and the ``params``; ``outputs``: the files written."""

    ao: np.ndarray
    depth: np.ndarray
    camera: Camera
    params: HBAOParams
    outputs: tuple

    @property
    def foreground(self) -> np.ndarray:
        """True where a pixel is geometry (:func:`hbao_ref.geometry.background_mask`'s rule with the
        params' ``background_depth``; docs/conventions.md)."""
        return ~background_mask(self.depth, background_depth=self.params.background_depth)

    @property
    def mean_accessibility(self) -> float:
        """The mean of ``ao`` over the foreground (1 when there is none)."""
        fg = self.foreground
        return float(self.ao[fg].mean()) if fg.any() else 1.0


# ----------------------------------------------------------------------------- inputs

def _normals_error(e: AmbiguousChannels, path: str) -> InputError:
    """The one message for ambiguous normals, whether or not ``normals`` was given."""
    first = e.candidates[0].split(",")[0].rsplit(".", 1)[0]
    return InputError(f"{e.kind} in {e.where}: ambiguous, candidates {', '.join(e.candidates)}; "
                      f"pass --normals {path}:CHANNELS (e.g. --normals {path}:{first}) or --no-normals")


def _normals_in_depth_file(depth_spec: str, encoding):
    """``(spec, encoding)`` of the normals a multilayer depth file holds, from its header alone; the
    spec is None when it holds none (reconstructed). A Blender file's ``<layer>.Normal`` is world-space."""
    path, _ = parse_spec(depth_spec)
    names = exr_names_quiet(str(path)) if str(path).lower().endswith(".exr") else None
    if not names:
        return None, encoding
    try:
        find_normal_channels(names, source=str(path))
    except AmbiguousChannels as e:  # loud, as with normals given: never reconstruct silently
        raise _normals_error(e, str(path)) from None
    except ValueError:  # no normals in the depth file: reconstructed
        return None, encoding
    blender = any(n.endswith("Normal.X") and "." in n[: -len("Normal.X")] for n in names)
    return str(path), encoding or ("world" if blender else "eye_gl")


def read_job_inputs(job: AOJob):
    """Read ``job``'s inputs: ``(depth, camera, normals, camera_file)`` (normals None: reconstructed;
    camera_file None without a camera file). Raises :class:`~hbao_ref.io.InputError` naming the file."""
    camfile = load_camera(job.camera) if job.camera is not None else None
    depth_kw = {}
    if job.depth_encoding != "linear":
        if job.near is not None or job.far is not None:
            depth_kw = {"near": job.near, "far": job.far}
        elif camfile is not None:
            depth_kw = camfile.depth_kwargs()
    if camfile is not None:
        cam = camfile.camera
    else:  # only a field of view (or ortho height): the size comes from the depth image
        H, W = read_image(job.depth, kind="depth")[0].shape[:2]
        try:
            cam = (Camera.perspective(job.fovy, W, H) if job.fovy is not None
                   else Camera.orthographic(job.ortho_height, W, H))
        except ValueError as e:
            raise InputError(f"camera: {e}") from None
    if job.depth_encoding not in ("linear", "ray") and not depth_kw:
        raise InputError(f"--depth-encoding {job.depth_encoding} needs --near/--far or a camera file with them "
                         "(or its projection)")
    depth = read_depth(job.depth, camera=cam, encoding=job.depth_encoding, **depth_kw)
    if depth.shape != cam.shape:
        raise InputError(f"--depth {job.depth}: image is {depth.shape[1]}x{depth.shape[0]} but the camera is "
                         f"{cam.width}x{cam.height}")
    normals = None
    if not job.no_normals:
        spec, encoding = job.normals, job.normal_encoding
        if spec is None:
            spec, encoding = _normals_in_depth_file(job.depth, encoding)
        if spec is not None:
            encoding = encoding or "eye_gl"
            c2w = None
            if encoding.endswith("world"):
                c2w = camfile.camera_to_world if camfile is not None else None
                if c2w is None:
                    raise InputError(f"normals in {spec} are world-space ({encoding}): "
                                     "give --camera with a camera_to_world matrix")
            try:
                normals = read_normals(spec, depth=depth, camera=cam, encoding=encoding, camera_to_world=c2w)
            except AmbiguousChannels as e:
                raise _normals_error(e, str(parse_spec(spec)[0])) from None
    return depth, cam, normals, camfile


# ----------------------------------------------------------------------------- compute and write

def write_ao_outputs(depth, camera: Camera, params: HBAOParams | None = None, *, output, normals=None,
                     blur: BlurParams | None = BlurParams(), resolution: str = "full", dtype=np.float64,
                     png=None, dump_stages=None, workers: int | None = None, progress: bool = False) -> np.ndarray:
    """Compute :func:`hbao_ref.render` and write its AO EXR (and PNG, stage dump); returns the AO.

    Writes into the caller's open output transaction (:func:`hbao_ref.io.output_transaction`), where
    ``output``, ``png`` and ``dump_stages`` must be declared; the caller commits.
    """
    run = dict(normals=normals, blur=blur, resolution=resolution, dtype=dtype, workers=workers, progress=progress)
    if dump_stages is None:
        ao, stages = render(depth, camera, params, **run), None
    else:
        ao, stages = render(depth, camera, params, return_stages=True, **run)
    write_ao_exr(output, ao)
    if png:
        write_png(png, np.clip(ao, 0, 1))
    if stages is not None:
        from .stages_io import write_stages

        # the switches tell compare_stages which stages can change the AO (docs/tolerances.md)
        write_stages(dump_stages, stages, meta={"params": (params or HBAOParams()).to_dict(),
                                                "normals": "given" if normals is not None else "reconstructed"})
    return ao


def run_ao_job(job: AOJob, *, workers: int | None = None, progress: bool = False, transaction=None) -> AOResult:
    """Run ``job``: declare its files, read its inputs, compute, write its outputs (all or nothing).

    Parameters
    ----------
    job : AOJob
    workers : int, optional
        Threads (default: the number of CPUs); the result does not depend on it.
    progress : bool
        A progress bar on standard error.
    transaction : OutputTransaction, optional
        An open :func:`hbao_ref.io.output_transaction` to write into (the caller commits; it may have
        declared other inputs, such as the parameter files the job was made from). Default: the job's own,
        committed before returning.

    Returns
    -------
    AOResult

    Raises
    ------
    InputError
        A file or parameter the run cannot use, named (nothing is written).
    """
    if not isinstance(job, AOJob):
        raise ValueError(f"job must be an AOJob, got {type(job).__name__}")
    if job.output is None:
        raise ValueError("run_ao_job needs a job with an output")
    if transaction is None:
        with output_transaction() as tx:
            return run_ao_job(job, workers=workers, progress=progress, transaction=tx)
    tx = transaction
    # every output is validated (and its temporary created) before any input is read (docs/stability.md)
    for what, path in job.inputs:
        tx.add_input(path, what=what)
    for what, path, directory in job._files("output", directories=True):
        tx.output(path, what=what, directory=directory)
    depth, cam, normals, _ = read_job_inputs(job)
    ao = write_ao_outputs(depth, cam, job.params, output=job.output, normals=normals, blur=job.blur,
                          resolution=job.resolution, dtype=np.dtype(job.dtype).type, png=job.png,
                          dump_stages=job.dump_stages, workers=workers, progress=progress)
    return AOResult(ao, depth, cam, job.params, tuple(p for _, p in job.outputs))
