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

import numpy as np


# ----------------------------------------------------------------------------- frame patterns

_TOKEN = re.compile(r"%%|\\#|#+|%(0\d+)?d")
#: Literal tokens: ``%%`` is ``%`` and ``\#`` is ``#`` (a ``#`` that is part of a name, not a frame token).
_LITERAL = {"%%": "%", "\\#": "#"}
#: The most digits a frame token may pad to (``%032d``, 32 ``#``): beyond, the name is no file name anyone
#: means (``%099999999999d`` asked for a 10^11-character name), and it is refused naming its option.
MAX_PAD = 32
#: The most frames one batch takes (``--frames``, ``run_batch(frames=...)``): 100 000 frames is 69 minutes
#: at 24 frames per second, longer than any shot; the client resolves each frame's files before anything
#: is sent, which took 2.9 s for 100 000 frames without a depth file here (2 cores at load 6.5).
MAX_FRAMES = 100_000
#: Frame numbers are below this (printf's ``%d`` of a 64-bit int; a 5000-digit number is refused by name).
MAX_FRAME_NUMBER = 10**9


def has_frame_token(pattern: str) -> bool:
    """True if ``pattern`` holds a frame token (``####`` or ``%04d``; not ``%%`` or ``\\#``)."""
    return any(m.group(0) not in _LITERAL for m in _TOKEN.finditer(str(pattern)))


def check_pattern(what: str, pattern: str) -> None:
    """Refuse (``ValueError`` naming ``what``) a pattern whose tokens pad to more than :data:`MAX_PAD` digits."""
    for m in _TOKEN.finditer(str(pattern)):
        t = m.group(0)
        width = len(t) if t.startswith("#") else (len(m.group(1)) and int(m.group(1)[:6])) if m.group(1) else 0
        if width > MAX_PAD:
            raise ValueError(f"{what} {pattern}: the frame token {t[:12]}{'...' if len(t) > 12 else ''} pads to "
                             f"{'more than 99999' if width >= 99999 else width} digits; at most {MAX_PAD}")


def frame_path(pattern: str, frame: int) -> str:
    """``pattern`` with every frame token replaced by ``frame``.

    ``#`` runs pad to their length (``####`` -> ``0007``; a longer number is
    written whole), ``%0Nd`` pads to ``N``, ``%d`` does not pad, ``%%`` is
    ``%`` and ``\\#`` is ``#``. A pattern without a frame token is the same file for every frame.

    >>> frame_path("ao.####.exr", 7), frame_path("ao_%03d.exr", 12), frame_path("a%%_#.exr", 3)
    ('ao.0007.exr', 'ao_012.exr', 'a%_3.exr')
    >>> frame_path("take\\#2/ao.####.exr", 7)
    'take#2/ao.0007.exr'
    """
    frame = int(frame)

    def sub(m):
        t = m.group(0)
        if t in _LITERAL:
            return _LITERAL[t]
        if t.startswith("#"):
            return f"{frame:0{len(t)}d}"
        return f"{frame:0{int(m.group(1))}d}" if m.group(1) else str(frame)

    return _TOKEN.sub(sub, str(pattern))


def parse_frames(text: str) -> list[int]:
    """``"FIRST-LAST"`` (inclusive) or ``"N"`` to a list of frame numbers (>= 0), at most :data:`MAX_FRAMES`.

    >>> parse_frames("3-6"), parse_frames("12")
    ([3, 4, 5, 6], [12])
    """
    m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", str(text)[:1000])
    if not m or len(str(text)) > 1000:
        raise ValueError(f"--frames: expected FIRST-LAST or N (non-negative integers), got {str(text)[:40]!r}"
                         + ("..." if len(str(text)) > 40 else ""))
    nums = [g for g in m.groups() if g is not None]
    for g in nums:
        if len(g.lstrip("0")) > 9 or int(g) >= MAX_FRAME_NUMBER:
            shown = g if len(g) <= 20 else f"a {len(g)}-digit number"
            raise ValueError(f"--frames: {shown} is not a frame number (at most {MAX_FRAME_NUMBER - 1})")
    first = int(nums[0])
    last = int(nums[1]) if len(nums) > 1 else first
    if last < first:
        raise ValueError(f"--frames: LAST ({last}) is before FIRST ({first})")
    if last - first + 1 > MAX_FRAMES:
        raise ValueError(f"--frames: {last - first + 1} frames; a batch takes at most {MAX_FRAMES}")
    return list(range(first, last + 1))


def frame_list(frames) -> list[int]:
    """Frame numbers from an iterable of ints (or ``"FIRST-LAST"``): sorted, distinct, checked, bounded.

    Raises ``ValueError`` naming ``frames`` for a non-integer, a negative number or one of
    :data:`MAX_FRAME_NUMBER` or more, or more than :data:`MAX_FRAMES` distinct frames (found without
    reading the rest of the iterable).
    """
    if isinstance(frames, str):
        return parse_frames(frames)
    seen = set()
    try:
        it = iter(frames)
    except TypeError:
        raise ValueError(f"frames must be an iterable of frame numbers or 'FIRST-LAST', got {type(frames).__name__}") from None
    for f in it:
        if isinstance(f, bool) or not isinstance(f, (int, np.integer)) or not 0 <= f < MAX_FRAME_NUMBER:
            raise ValueError(f"frames must be integers in [0, {MAX_FRAME_NUMBER - 1}], got {str(f)[:40]!r}")
        seen.add(int(f))
        if len(seen) > MAX_FRAMES:
            raise ValueError(f"frames: more than {MAX_FRAMES} frames; a batch takes at most {MAX_FRAMES}")
    if not seen:
        raise ValueError("frames must hold at least one frame number")
    return sorted(seen)


def ranges(frames) -> str:
    """Frame numbers as a range list: ``[1, 2, 3, 7, 9, 10]`` -> ``"1-3, 7, 9-10"``.

    >>> ranges([4, 5, 6, 3000]), ranges([2])
    ('4-6, 3000', '2')
    """
    out, run = [], []
    for f in sorted(frames):
        if run and f == run[-1] + 1:
            run.append(f)
            continue
        if run:
            out.append(str(run[0]) if len(run) == 1 else f"{run[0]}-{run[-1]}")
        run = [f]
    if run:
        out.append(str(run[0]) if len(run) == 1 else f"{run[0]}-{run[-1]}")
    return ", ".join(out)


def _pattern_rx(pat: str) -> str:
    rx, pos = "", 0  # the pattern as a regular expression, one group per token
    for m in _TOKEN.finditer(pat):
        t = m.group(0)
        rx += re.escape(pat[pos:m.start()]) + (re.escape(_LITERAL[t]) if t in _LITERAL else r"(\d+)")
        pos = m.end()
    return rx + re.escape(pat[pos:])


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
        rx = _pattern_rx(pat)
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
    # every token becomes '*' (the literal ones their character); the literal parts are escaped for glob
    out, pos = "", 0
    for m in _TOKEN.finditer(pat):
        t = m.group(0)
        out += glob.escape(pat[pos:m.start()]) + (glob.escape(_LITERAL[t]) if t in _LITERAL else "*")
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
    status : {"written", "skipped", "failed", "missing"}
        ``"skipped"``: the manifest lists the frame with the same key and its
        outputs are unchanged, so nothing was computed or touched.
        ``"missing"``: a frame asked for (``frames=``) whose depth file does not
        exist; found on the client, never sent to the cluster.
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
    def missing(self) -> list[int]:
        """Frames asked for whose depth file does not exist (never sent to the cluster)."""
        return self._with("missing")

    @property
    def ok(self) -> bool:
        """True when no frame failed or was missing (the CLI's exit status 0)."""
        return not self.failed and not self.missing

    def summary(self) -> str:
        """One line: counts, the rate, and the failed and missing frames as range lists (``4-3000``)."""
        n = len(self.frames)
        s = (f"{n} frame{'s' * (n != 1)}: {len(self.written)} written, {len(self.skipped)} skipped (unchanged), "
             f"{len(self.failed)} failed")
        if self.missing:
            s += f", {len(self.missing)} missing"
        s += f" in {self.seconds:.1f} s"
        if self.written and self.seconds > 0:
            s += f" ({len(self.written) / self.seconds:.2f} frames/s)"
        if self.failed:
            s += "; failed frames: " + ranges(self.failed)
        if self.missing:
            s += "; missing frames (no depth file): " + ranges(self.missing)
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
