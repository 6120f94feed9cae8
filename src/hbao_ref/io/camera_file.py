"""Camera JSON files: :func:`load_camera`, :func:`save_camera` (schema: ``docs/io.md``).

Part of :mod:`hbao_ref.io`.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import KW_ONLY, dataclass
from pathlib import Path

import numpy as np

from .. import _validate
from ..camera import Camera
from ._files import InputError, camera_to_world_matrix, check_file, check_matrix, file_label, input_error, read_json
from ._outputs import atomic_write

__all__ = [
    "CameraFile",
    "load_camera",
    "save_camera",
]

# =============================================================================================
# Camera files
# =============================================================================================

_CAMERA_KEYS = {
    "width",
    "height",
    "fovy_deg",
    "aspect",
    "projection",
    "ortho_height",
    "ortho_width",
    "fx",
    "fy",
    "cx",
    "cy",
    "ortho",
    "camera_to_world",
    "near",
    "far",
}


@dataclass(frozen=True, eq=False)
class CameraFile:
    """What a camera JSON file holds (schema: ``docs/io.md``).

    Attributes
    ----------
    camera : Camera
        The camera (``docs/conventions.md``).
    camera_to_world : ndarray (4, 4) or None
        Row-major eye-to-world matrix (Blender's ``matrix_world``), for
        world-space normals.
    near, far : float or None
        Clip planes of hardware depth buffers (``far`` may be ``inf``).
    projection : ndarray (4, 4) or None
        The OpenGL projection matrix, when the file gave one.
    path : Path or None
        The file it came from.
    """

    camera: Camera
    _: KW_ONLY
    camera_to_world: np.ndarray | None = None
    near: float | None = None
    far: float | None = None
    projection: np.ndarray | None = None
    path: Path | None = None

    def depth_kwargs(self) -> dict:
        """Keyword arguments for hardware depth in :func:`read_depth`: near/far if known, else the projection."""
        if self.near is not None:
            return {"near": self.near, "far": self.far}
        if self.projection is not None:
            return {"projection": self.projection}
        return {}


def _json_number(src, key, v, *, allow_inf=False) -> float:
    """A number of the camera file (:func:`hbao_ref._validate.number`); ``allow_inf``: ``+inf`` (or the
    string ``"inf"``, JSON having no infinity) is accepted, ``-inf`` never."""
    if isinstance(v, str) and allow_inf and v.strip().lower() in ("inf", "+inf", "infinity"):
        return math.inf
    with input_error(f"camera file {file_label(src)}: "):
        f = _validate.number(repr(key), v, allow_inf=allow_inf)
        if f == -math.inf:
            raise ValueError(f"{key!r} must be finite or +inf, got {v!r}")
    return f


def _json_int(src, key, v) -> int:
    """A positive integer of the camera file (:func:`hbao_ref._validate.integer`)."""
    with input_error(f"camera file {file_label(src)}: "):
        return _validate.integer(repr(key), v, lo=1)


def _planes_of(P: np.ndarray) -> list[tuple[float, float]]:
    """(d at NDC lo, d at NDC hi) for the GL [-1, 1] and the [0, 1] readings of a projection's z row."""
    a, b = P[2, 2], P[2, 3]
    ortho = np.allclose(P[3], [0, 0, 0, 1], atol=1e-12)
    out = []
    for lo, hi in ((-1.0, 1.0), (0.0, 1.0)):
        with np.errstate(divide="ignore", invalid="ignore"):
            if ortho:
                ds = tuple((b - z) / a if a != 0 else math.nan for z in (lo, hi))
            else:
                ds = tuple(b / (z + a) if z + a != 0 else math.inf for z in (lo, hi))
        out.append(tuple(float(x) for x in ds))
    return out


def _close(x, y, rtol=1e-3):
    if math.isinf(x) or math.isinf(y):
        return x == y
    return abs(x - y) <= rtol * max(abs(x), abs(y))


def _camera_from_dict(d: dict, src) -> CameraFile:
    if not isinstance(d, dict):
        raise InputError(f"camera file {file_label(src)}: expected a JSON object, got {type(d).__name__}")
    unknown = sorted(set(d) - _CAMERA_KEYS)
    if unknown:
        raise InputError(
            f"camera file {file_label(src)}: unknown key(s) {', '.join(map(repr, unknown))}; "
            f"allowed: {', '.join(sorted(_CAMERA_KEYS))}"
        )
    for k in ("width", "height"):
        if k not in d:
            raise InputError(f"camera file {file_label(src)}: missing {k!r}")
    w = _json_int(src, "width", d["width"])
    h = _json_int(src, "height", d["height"])
    models = [m for m, keys in (("fovy_deg", ("fovy_deg",)), ("ortho_height", ("ortho_height",)),
                                ("intrinsics", ("fx", "fy", "cx", "cy")), ("projection", ("projection",)))
              if any(k in d for k in keys)]
    if not models:
        raise InputError(
            f"camera file {file_label(src)}: missing the camera: give 'fovy_deg', 'projection', 'ortho_height' "
            "or 'fx'/'fy'/'cx'/'cy'"
        )
    for k, owner in (("aspect", "fovy_deg"), ("ortho_width", "ortho_height"), ("ortho", "intrinsics")):
        if k in d and owner not in models:
            raise InputError(f"camera file {file_label(src)}: {k!r} is only allowed with {owner!r}")
    projection = None
    cams = {}
    for model in models:
        try:
            if model == "fovy_deg":
                fovy = _json_number(src, "fovy_deg", d["fovy_deg"])
                if not 0.0 < fovy < 180.0:
                    raise InputError(f"camera file {file_label(src)}: 'fovy_deg' must lie in (0, 180), got {d['fovy_deg']!r}")
                aspect = _json_number(src, "aspect", d["aspect"]) if "aspect" in d else None
                cams[model] = Camera.perspective(fovy, w, h, aspect=aspect)
            elif model == "projection":
                projection = check_matrix(f"camera file '{src}': 'projection'", d["projection"])
                cams[model] = Camera.from_projection(projection, w, h)
            elif model == "ortho_height":
                vh = _json_number(src, "ortho_height", d["ortho_height"])
                vw = _json_number(src, "ortho_width", d["ortho_width"]) if "ortho_width" in d else None
                cams[model] = Camera.orthographic(vh, w, h, view_width=vw)
            else:
                missing = [k for k in ("fx", "fy", "cx", "cy") if k not in d]
                if missing:
                    raise InputError(f"camera file {file_label(src)}: missing {', '.join(map(repr, missing))}")
                vals = {k: _json_number(src, k, d[k]) for k in ("fx", "fy", "cx", "cy")}
                ortho = d.get("ortho", False)
                if not isinstance(ortho, bool):
                    raise InputError(f"camera file {file_label(src)}: 'ortho' must be true or false, got {ortho!r}")
                cams[model] = Camera(w, h, vals["fx"], vals["fy"], vals["cx"], vals["cy"], ortho=ortho)
        except InputError:
            raise
        except ValueError as e:
            raise InputError(f"camera file {file_label(src)}: {model}: {e}") from None
    # Redundant descriptions (e.g. fovy_deg and Blender's float32 projection) must agree.
    cam = cams[models[0]]
    for model in models[1:]:
        other = cams[model]
        tol = 1e-4 * max(w, h)
        if other.ortho != cam.ortho or not np.allclose(
            [other.fx, other.fy, other.cx, other.cy], [cam.fx, cam.fy, cam.cx, cam.cy], rtol=1e-4, atol=tol
        ):
            raise InputError(
                f"camera file {file_label(src)}: {models[0]!r} and {model!r} describe different cameras "
                f"({cam} vs {other})"
            )
    near = far = None
    if ("near" in d) != ("far" in d):
        raise InputError(
            f"camera file {file_label(src)}: give both 'near' and 'far' or neither "
            "(\"far\": \"inf\" for an infinite far plane)"
        )
    if "near" in d:
        near = _json_number(src, "near", d["near"])
        far = _json_number(src, "far", d["far"], allow_inf=True)
        if not near > 0:
            raise InputError(f"camera file {file_label(src)}: 'near' must be > 0, got {d['near']!r}")
        if not far > near:
            raise InputError(f"camera file {file_label(src)}: 'far' must be > 'near', got near={near}, far={far}")
        if cam.ortho and math.isinf(far):
            raise InputError(f"camera file {file_label(src)}: 'far' = inf is impossible for an orthographic camera")
        if projection is not None:
            ok = any(
                (_close(p, near) and _close(q, far)) or (_close(p, far) and _close(q, near))
                for p, q in _planes_of(projection)
            )
            if not ok:
                raise InputError(
                    f"camera file {file_label(src)}: 'near'/'far' ({near}, {far}) disagree with the clip planes of "
                    f"'projection' ({_planes_of(projection)[0]} read as OpenGL)"
                )
    c2w = None
    if "camera_to_world" in d:
        c2w = camera_to_world_matrix(d["camera_to_world"], f"camera file '{src}': 'camera_to_world'")
        c2w.setflags(write=False)
    if projection is not None:
        projection.setflags(write=False)
    return CameraFile(cam, camera_to_world=c2w, near=near, far=far, projection=projection,
                      path=Path(src) if src is not None else None)


def load_camera(path) -> CameraFile:
    """Read a camera JSON file (schema: ``docs/io.md``).

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    CameraFile

    Raises
    ------
    InputError
        Missing or empty file, malformed JSON, missing or unknown keys,
        nonsense values (e.g. ``width <= 0``, ``fovy_deg`` outside
        ``(0, 180)``); the message names the file and the key.
    """
    path = check_file(path, "camera file")
    d = read_json(path, what="camera file")
    return _camera_from_dict(d, path)


def save_camera(
    path,
    camera: Camera | CameraFile,
    *,
    projection=None,
    camera_to_world=None,
    near: float | None = None,
    far: float | None = None,
) -> None:
    """Write a camera JSON file (schema: ``docs/io.md``), atomically.

    Parameters
    ----------
    path : str or os.PathLike
    camera : Camera or CameraFile
        A :class:`CameraFile` supplies the other fields (keyword arguments
        then must not be given).
    projection : (4, 4) array_like, optional
        Written instead of the intrinsics; must describe ``camera``.
    camera_to_world : (4, 4) array_like, optional
    near, far : float, optional
        Both or neither; ``far = inf`` is written as ``"inf"``.

    Notes
    -----
    Without a projection the camera is written exactly as intrinsics
    (``fx``, ``fy``, ``cx``, ``cy``, ``ortho``). The result is validated by
    the same code :func:`load_camera` uses before anything is written.
    """
    path = Path(os.fspath(path))
    if isinstance(camera, CameraFile):
        if any(x is not None for x in (projection, camera_to_world, near, far)):
            raise InputError(f"cannot write camera file {file_label(path)}: give a CameraFile or keyword fields, not both")
        cf = camera
        camera, projection, camera_to_world, near, far = cf.camera, cf.projection, cf.camera_to_world, cf.near, cf.far
    if not isinstance(camera, Camera):
        raise InputError(f"cannot write camera file {file_label(path)}: expected a Camera, got {type(camera).__name__}")
    d: dict = {"width": camera.width, "height": camera.height}
    if projection is not None:
        P = check_matrix("projection", projection)
        try:
            back = Camera.from_projection(P, camera.width, camera.height)
        except ValueError as e:
            raise InputError(f"cannot write camera file {file_label(path)}: projection: {e}") from None
        if back.ortho != camera.ortho or not np.allclose(
            [back.fx, back.fy, back.cx, back.cy], [camera.fx, camera.fy, camera.cx, camera.cy], rtol=1e-9, atol=1e-9
        ):
            raise InputError(f"cannot write camera file {file_label(path)}: projection does not describe the camera")
        d["projection"] = P.tolist()
    else:
        d.update(fx=camera.fx, fy=camera.fy, cx=camera.cx, cy=camera.cy)
        if camera.ortho:
            d["ortho"] = True
    if (near is None) != (far is None):
        raise InputError(f"cannot write camera file {file_label(path)}: give both near and far or neither")
    if near is not None:
        d["near"] = float(near)
        d["far"] = "inf" if math.isinf(float(far)) else float(far)
    if camera_to_world is not None:
        d["camera_to_world"] = check_matrix("camera_to_world", camera_to_world).tolist()
    _camera_from_dict(json.loads(json.dumps(d)), path)  # validate before writing
    text = json.dumps(d, indent=2) + "\n"

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())

    atomic_write(path, write, "camera file")
