"""Frame patterns, per-frame reports and the frame task of ``hbao-ref batch`` (docs/batch.md).

Part of :mod:`hbao_ref.batch`, which re-exports the public names (import them from there). The frame
task runs a frame's :class:`hbao_ref.jobs.AOJob` with :func:`hbao_ref.jobs.run_ao_job`, the function
``hbao-ref ao`` calls, so a frame is bit for bit what ``hbao-ref ao`` writes. Conventions:
docs/conventions.md.
"""

from __future__ import annotations

import glob
import hashlib
import re
import time
from dataclasses import KW_ONLY, dataclass


# ----------------------------------------------------------------------------- frame patterns

_TOKEN = re.compile(r"%%|#+|%(0\d+)?d")


def has_frame_token(pattern: str) -> bool:
    """True if ``pattern`` holds a frame token (``####`` or ``%04d``)."""
    return any(m.group(0) != "%%" for m in _TOKEN.finditer(str(pattern)))


def frame_path(pattern: str, frame: int) -> str:
    """``pattern`` with every frame token replaced by ``frame``.

    ``#`` runs pad to their length (``####`` -> ``0007``; a longer number is
    written whole), ``%0Nd`` pads to ``N``, ``%d`` does not pad, ``%%`` is
    ``%``. A pattern without a token is returned as it is.

    >>> frame_path("ao.####.exr", 7), frame_path("ao_%03d.exr", 12), frame_path("a%%_#.exr", 3)
    ('ao.0007.exr', 'ao_012.exr', 'a%_3.exr')
    """
    frame = int(frame)

    def sub(m):
        t = m.group(0)
        if t == "%%":
            return "%"
        if t.startswith("#"):
            return f"{frame:0{len(t)}d}"
        return f"{frame:0{int(m.group(1))}d}" if m.group(1) else str(frame)

    return _TOKEN.sub(sub, str(pattern))


def parse_frames(text: str) -> list[int]:
    """``"FIRST-LAST"`` (inclusive) or ``"N"`` to a list of frame numbers (>= 0).

    >>> parse_frames("3-6"), parse_frames("12")
    ([3, 4, 5, 6], [12])
    """
    m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", str(text))
    if not m:
        raise ValueError(f"--frames: expected FIRST-LAST or N (non-negative integers), got {text!r}")
    first = int(m.group(1))
    last = int(m.group(2)) if m.group(2) is not None else first
    if last < first:
        raise ValueError(f"--frames: LAST ({last}) is before FIRST ({first})")
    if last - first >= 10**7:
        raise ValueError(f"--frames: {last - first + 1} frames is more than 10^7")
    return list(range(first, last + 1))


def discover_frames(pattern: str) -> list[int]:
    """The frame numbers of the existing files that ``pattern`` names, sorted.

    A file counts when :func:`frame_path` of its number gives its name back
    (so ``####`` does not match ``12``). A ``:CHANNEL`` suffix of an input
    spec is allowed.
    """
    candidates = [str(pattern)]
    if ":" in str(pattern):
        candidates.append(str(pattern).rsplit(":", 1)[0])
    for pat in candidates:
        if not has_frame_token(pat):
            continue
        rx, pos = "", 0  # the pattern as a regular expression, one group per token
        for m in _TOKEN.finditer(pat):
            rx += re.escape(pat[pos:m.start()]) + ("%" if m.group(0) == "%%" else r"(\d+)")
            pos = m.end()
        rx += re.escape(pat[pos:])
        frames = set()
        for name in _walk_glob(pat):
            mm = re.fullmatch(rx, name)
            nums = {int(x) for x in mm.groups()} if mm else set()
            if len(nums) == 1 and frame_path(pat, next(iter(nums))) == name:
                frames.add(nums.pop())
        if frames:
            return sorted(frames)
    return []


def _walk_glob(pat: str) -> list[str]:
    # every token (not %%) becomes '*'; the literal parts are escaped for glob
    out, pos = "", 0
    for m in _TOKEN.finditer(pat):
        out += glob.escape(pat[pos:m.start()]) + ("%" if m.group(0) == "%%" else "*")
        pos = m.end()
    out += glob.escape(pat[pos:])
    return glob.glob(out)


# ----------------------------------------------------------------------------- reports

@dataclass(frozen=True)
class FrameReport:
    """What happened to one frame.

    Attributes
    ----------
    frame : int
    status : {"written", "skipped", "failed"}
        ``"skipped"``: the manifest lists the frame with the same key and its
        outputs are unchanged, so nothing was computed or touched.
    outputs : tuple of str
        The frame's output files (EXR, then PNG if any).
    error : str or None
        One line: why the frame failed. ``error``, ``seconds`` and ``worker``
        are keyword-only.
    seconds : float
        Wall time of the frame on its worker (0 when skipped).
    worker : str or None
        Address of the worker that wrote it.
    """

    frame: int
    status: str
    outputs: tuple
    _: KW_ONLY
    error: str | None = None
    seconds: float = 0.0
    worker: str | None = None


@dataclass(frozen=True)
class BatchReport:
    """Per-frame report of :func:`run_batch`, in frame order, and the wall time of the run."""

    frames: tuple
    seconds: float
    manifest: str

    def _with(self, status):
        return [r.frame for r in self.frames if r.status == status]

    @property
    def written(self) -> list[int]:
        return self._with("written")

    @property
    def skipped(self) -> list[int]:
        return self._with("skipped")

    @property
    def failed(self) -> list[int]:
        return self._with("failed")

    @property
    def ok(self) -> bool:
        """True when no frame failed (the CLI's exit status 0)."""
        return not self.failed

    def summary(self) -> str:
        """One line: counts, the rate, and the failed frames by number."""
        n = len(self.frames)
        s = (f"{n} frame{'s' * (n != 1)}: {len(self.written)} written, {len(self.skipped)} skipped (unchanged), "
             f"{len(self.failed)} failed in {self.seconds:.1f} s")
        if self.written and self.seconds > 0:
            s += f" ({len(self.written) / self.seconds:.2f} frames/s)"
        if self.failed:
            s += "; failed frames: " + ", ".join(map(str, self.failed))
        return s


# ----------------------------------------------------------------------------- the frame task

def sha256_file(path) -> str:
    """SHA-256 of a file's bytes, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def frame_task(frame: int, job_json: str, threads: int) -> dict:
    """Compute one frame on a worker: the job of ``job_json`` (:meth:`hbao_ref.jobs.AOJob.to_json`) by
    :func:`hbao_ref.jobs.run_ao_job`, the function ``hbao-ref ao`` calls.

    The EXR and the PNG are written in one output transaction: both go to temporaries and are renamed
    into place only when both are complete; a failure leaves the old outputs (docs/stability.md, "The
    file contract"). Returns ``{"frame", "error", "seconds"}`` and, without an error, ``"outputs"``: the
    SHA-256 of each file written.
    """
    from .jobs import AOJob, run_ao_job

    t0 = time.perf_counter()
    try:
        job = AOJob.from_json(job_json)
        run_ao_job(job, workers=threads)
    except (ValueError, OSError) as e:  # io.InputError is a ValueError
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        return {"frame": frame, "error": msg, "seconds": time.perf_counter() - t0}
    except MemoryError:
        return {"frame": frame, "error": "not enough memory for this image (try --resolution half or --float32)",
                "seconds": time.perf_counter() - t0}
    outputs = {p: sha256_file(p) for _, p in job.outputs}
    return {"frame": frame, "error": None, "outputs": outputs, "seconds": time.perf_counter() - t0}
