"""A GLSL port of the sampled estimator, run with moderngl on a headless EGL context.

This is what a GPU port looks like when it is checked against the oracle: the
shader (``hbao.comp``, a ``#version 430`` compute shader, one invocation per
pixel, float32 throughout) computes every stage itself from the same inputs a
renderer has, a linear-depth texture, optional normals, the camera intrinsics
and the noise tile:

* step 1: unprojection of the pixel centre from the R32F depth texture;
* step 2: the min_diff face normal (or the cleaned given normal);
* steps 3-8: projected radius, step count, rotation and jitter from the RG32F
  noise texture, march with snapping, per-sample tangent and angle bias,
  per-sample attenuation recurrence, off-screen clamp/skip, result;
* every port-convention switch of :class:`HBAOParams` (``angle_bias_mode``,
  ``tangent``, ``snapping``, ``offscreen="edge_depth"``, ``step_count``,
  ``sky_depth``, ``contrast``), so the presets (``HBAOParams.preset``) run
  too;
* the N.V estimator of the HBAO+ lineage (``estimator="ndotv"``, ``ndotv_bias``,
  ``power``, ``march_radius_scale``, ``step_count="fixed"``, ``march_start``,
  ``deinterleave``, ``small_scale_ao``, ``large_scale_ao``; docs/algorithm.md,
  "The N.V estimator"), so the presets ``gl_ssao``, ``gl_ssao_cacheaware`` and
  ``hbao_plus`` run too; and deliberate bugs (:data:`BUGS`, ``#define`` switches) for the
  negative controls of docs/porting.md.

:func:`run_glsl_blur` is the port of :func:`hbao_ref.blur.cross_bilateral_blur`
(``blur.comp``: separable X then Y pass, or the exact 2-D filter).

Nothing computed by the NumPy reference is uploaded. The tests
(``tests/test_glsl_port.py``) compare the output with
``hbao_ref.hbao(..., dtype=np.float64)``; measured agreement and the reason for
the residual differences are in ``docs/glsl_port.md``.

Requires ``moderngl`` (the ``gl`` extra) and an EGL driver able to give an
OpenGL 4.3 core context; on a machine without a GPU Mesa's llvmpipe does
(Debian/Ubuntu: ``apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri``).
Conventions (frames, pixel centres, depth, normals, noise layout):
``docs/conventions.md``.
"""

from __future__ import annotations

import math
from importlib import resources

import numpy as np

from .._compat import keyword_only_options
from .._errstate import own_errstate
from ..camera import Camera
from ..estimator import MAX_RADIUS_PX as _MAX_RADIUS_PX  # the estimator's cap on R_px
from ..noise import check_noise, noise_texture
from ..params import BlurParams, HBAOParams, check_params

__all__ = ["gl_available", "gl_unavailable_reason", "gl_renderer", "run_glsl_hbao", "run_glsl_blur", "shader_source",
           "GLSLHBAO", "BUGS"]

#: Work-group size of the compute shader (``local_size_x/y`` in hbao.comp).
_GROUP = 8

_ctx = None
_ctx_error: str | None = None
_programs: dict = {}


@keyword_only_options
def shader_source(*, name: str = "hbao.comp") -> str:
    """The GLSL source of one of the port's shaders (shipped next to this module)."""
    return resources.files(__package__).joinpath(name).read_text(encoding="utf-8")


def _context():
    """The shared standalone EGL context (created once); raises RuntimeError if none can be made."""
    global _ctx, _ctx_error
    if _ctx is not None:
        return _ctx
    if _ctx_error is not None:
        raise RuntimeError(_ctx_error)
    try:
        import moderngl
    except ImportError as e:  # pragma: no cover - depends on the environment
        _ctx_error = f"moderngl is not installed ({e}); pip install 'hbao-ref[gl]'"
        raise RuntimeError(_ctx_error) from None
    try:
        _ctx = moderngl.create_standalone_context(backend="egl", require=430)
    except Exception as e:  # pragma: no cover - depends on the environment
        _ctx_error = (f"cannot create an OpenGL 4.3 EGL context ({type(e).__name__}: {e}); "
                      "install Mesa's EGL (libegl1 libegl-mesa0 libgl1-mesa-dri) or a GPU driver")
        raise RuntimeError(_ctx_error) from None
    return _ctx


def gl_available() -> bool:
    """True if an OpenGL 4.3 context can be created with moderngl's EGL backend."""
    try:
        _context()
    except RuntimeError:
        return False
    return True


def gl_unavailable_reason() -> str | None:
    """Why :func:`gl_available` is False (``None`` when it is True)."""
    return None if gl_available() else _ctx_error


def gl_renderer() -> str:
    """The GL_RENDERER string of the context (e.g. ``llvmpipe (LLVM 15.0.6, 256 bits)``)."""
    return _context().info["GL_RENDERER"]


#: The deliberate-bug switches of hbao.comp (``#define``), for negative controls (docs/porting.md).
BUGS = ("BUG_EDGE_CLAMP", "BUG_NO_BIAS", "BUG_FLIP_Y", "BUG_ANGLE_CLAMP")


def _with_defines(source: str, defines) -> str:
    if not defines:
        return source
    head, rest = source.split("\n", 1)  # "#version 430" must stay first
    return head + "\n" + "".join(f"#define {d} 1\n" for d in defines) + rest


def _program(name: str, defines=()):
    ctx = _context()
    key = (name, tuple(defines))
    prog = _programs.get(key)
    if prog is None:
        prog = ctx.compute_shader(_with_defines(shader_source(name=name), defines))
        _programs[key] = prog
    return prog


def _set(prog, name, value):
    """Set a uniform if the compiler kept it (unused uniforms are optimised away)."""
    try:
        prog[name].value = value
    except KeyError:
        pass


def _texture(ctx, arr: np.ndarray, components: int):
    """A float32 texture of an ``(H, W[, C])`` array, row-major: texelFetch(ivec2(col, row)) = arr[row, col]."""
    a = np.ascontiguousarray(arr, dtype=np.float32)
    h, w = a.shape[:2]
    tex = ctx.texture((w, h), components, a.tobytes(), dtype="f4", alignment=4)
    import moderngl

    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    tex.repeat_x = tex.repeat_y = False
    return tex


def _float32_or_inf(v: float) -> float:
    """``v`` as the float32 the shader will see (finite values beyond float32's range become inf)."""
    with np.errstate(over="ignore"):
        return float(np.float32(v))


class GLSLHBAO:
    """The compiled port; :func:`run_glsl_hbao` is the one-call form.

    ``GLSLHBAO().run(depth, camera, params, normals=..., noise=...)`` returns the
    ``(H, W)`` float32 accessibility image; with ``stages=True`` the pair
    ``(ao, stages)``, the stages the shader computed (``positions``,
    ``normals``, ``radius_px``, ``steps``, ``rotation``, ``jitter``, ``wao``,
    ``ao``; docs/stages.md layouts, float32). ``GLSLHBAO(bugs=("BUG_NO_BIAS",))``
    compiles the shader with deliberate bugs (:data:`BUGS`) for negative controls.
    """

    @keyword_only_options
    def __init__(self, *, bugs=()):
        bad = [b for b in bugs if b not in BUGS]
        if bad:
            raise ValueError(f"bugs must be among {', '.join(BUGS)}, got {', '.join(map(str, bad))}")
        self.ctx = _context()
        self.prog = _program("hbao.comp", tuple(bugs))

    def run(self, depth, camera: Camera, params: HBAOParams | None = None, *, normals=None, noise=None,
            stages: bool = False):
        params = check_params(params)
        if not isinstance(camera, Camera):
            raise ValueError(f"camera must be a hbao_ref.Camera, got {type(camera).__name__}")
        d = np.asarray(depth)
        if d.dtype == np.bool_ or not (np.issubdtype(d.dtype, np.floating) or np.issubdtype(d.dtype, np.integer)):
            raise ValueError(f"depth must be a real-valued array, got dtype {d.dtype}")
        if d.shape != camera.shape:
            raise ValueError(f"depth has shape {d.shape} but the camera is (H, W) = {camera.shape}")
        H, W = camera.shape
        with np.errstate(over="ignore", invalid="ignore"):
            d32 = d.astype(np.float32)

        if noise is not None:
            tile = check_noise(noise)
        elif params.noise == "none":
            tile = np.zeros((1, 1, 2))
        else:
            tile = noise_texture(size=params.noise_size, seed=params.seed)

        ctx, prog = self.ctx, self.prog
        res = []
        try:
            t_depth = _texture(ctx, d32, 1)
            res.append(t_depth)
            t_noise = _texture(ctx, tile.astype(np.float32), 2)
            res.append(t_noise)
            if normals is not None:
                nrm = np.asarray(normals)
                if nrm.shape != (H, W, 3):
                    raise ValueError(f"normals must have shape {(H, W, 3)} (H, W, 3), got {nrm.shape}")
                with np.errstate(over="ignore", invalid="ignore"):
                    n4 = np.zeros((H, W, 4), np.float32)
                    n4[..., :3] = nrm.astype(np.float32)
            else:
                n4 = np.zeros((1, 1, 4), np.float32)
            t_normals = _texture(ctx, n4, 4)
            res.append(t_normals)
            out = ctx.buffer(reserve=H * W * 4)
            res.append(out)
            per = 10 + params.directions
            st_buf = ctx.buffer(reserve=(H * W * per if stages else 1) * 4)
            res.append(st_buf)

            t_depth.use(0)
            t_normals.use(1)
            t_noise.use(2)
            _set(prog, "u_depth", 0)
            _set(prog, "u_normals", 1)
            _set(prog, "u_noise", 2)
            _set(prog, "u_size", (W, H))
            _set(prog, "u_cam", (camera.fx, camera.fy, camera.cx, camera.cy))
            _set(prog, "u_ortho", int(camera.ortho))
            _set(prog, "u_radius", params.radius)
            _set(prog, "u_directions", params.directions)
            _set(prog, "u_steps", params.steps)
            b = math.radians(params.angle_bias_deg)
            _set(prog, "u_cos_bias", math.cos(b))
            _set(prog, "u_sin_bias", math.sin(b))
            _set(prog, "u_tan_bias", math.tan(b))
            _set(prog, "u_bias_tangent", int(params.angle_bias_mode == "tangent"))
            _set(prog, "u_tangent_dir", int(params.tangent == "direction"))
            _set(prog, "u_snap_step", int(params.snapping == "step"))
            _set(prog, "u_quadratic", int(params.falloff == "quadratic"))
            _set(prog, "u_offscreen", {"skip": 0, "clamp": 1, "edge_depth": 2}[params.offscreen])
            _set(prog, "u_sdk_steps", int(params.step_count == "sdk"))
            cap = _MAX_RADIUS_PX if params.max_radius_px is None else min(params.max_radius_px, _MAX_RADIUS_PX)
            _set(prog, "u_max_radius_px", cap)
            _set(prog, "u_has_max_radius", int(params.max_radius_px is not None))
            _set(prog, "u_max_radius", cap)
            bgd = _float32_or_inf(params.background_depth)
            _set(prog, "u_has_bg_depth", int(math.isfinite(bgd)))
            _set(prog, "u_bg_depth", bgd if math.isfinite(bgd) else 0.0)
            _set(prog, "u_has_sky", int(params.sky_depth is not None))
            _set(prog, "u_sky_depth", 0.0 if params.sky_depth is None else _float32_or_inf(params.sky_depth))
            _set(prog, "u_contrast", params.contrast)
            _set(prog, "u_has_normals", int(normals is not None))
            _set(prog, "u_dump", int(bool(stages)))
            # The N.V estimator (docs/algorithm.md, "The N.V estimator"); getattr keeps the port running
            # with an HBAOParams that predates these fields (their defaults are the horizon's).
            small = getattr(params, "small_scale_ao", None)
            for name, value in dict(u_ndotv=int(getattr(params, "estimator", "horizon") == "ndotv"),
                                    u_ndotv_bias=float(getattr(params, "ndotv_bias", 0.0)),
                                    u_power=float(getattr(params, "power", 1.0)),
                                    u_march_scale=float(getattr(params, "march_radius_scale", 1.0)),
                                    u_fixed_steps=int(params.step_count == "fixed"),
                                    u_march_pixel=int(getattr(params, "march_start", "step") == "pixel"),
                                    u_grid=int(getattr(params, "deinterleave", 1)),
                                    u_has_small_scale=int(small is not None),
                                    u_small_scale=0.0 if small is None else float(small),
                                    u_large_scale=float(getattr(params, "large_scale_ao", 1.0))).items():
                _set(prog, name, value)
            out.bind_to_storage_buffer(0)
            st_buf.bind_to_storage_buffer(1)
            prog.run(-(-W // _GROUP), -(-H // _GROUP), 1)
            ctx.finish()
            ao = np.frombuffer(out.read(), dtype=np.float32).reshape(H, W).copy()
            if not stages:
                return ao
            raw = np.frombuffer(st_buf.read(), dtype=np.float32).reshape(H, W, per)
            st = {"positions": raw[..., 0:3].copy(), "normals": raw[..., 3:6].copy(),
                  "radius_px": raw[..., 6].copy(), "steps": raw[..., 7].astype(np.int64),
                  "rotation": raw[..., 8].copy(), "jitter": raw[..., 9].copy(), "wao": raw[..., 10:].copy(),
                  "ao": ao.copy()}
            return ao, st
        finally:
            for r in res:
                r.release()


@own_errstate
def run_glsl_hbao(depth, camera: Camera, params: HBAOParams | None = None, *, normals=None, noise=None,
                  stages: bool = False, bugs=()):
    """Run the GLSL port of :func:`hbao_ref.hbao` and return the ``(H, W)`` float32 accessibility.

    Every switch of :class:`HBAOParams` is honoured (uniforms of ``hbao.comp``). ``stages=True``
    returns ``(ao, stages)`` (:class:`GLSLHBAO`); ``bugs`` compiles deliberate bugs in (:data:`BUGS`).

    Same inputs and meaning as :func:`hbao_ref.hbao` (``docs/conventions.md``):
    ``depth`` linear eye depth (uploaded as R32F), ``camera``, ``params``
    (``HBAOParams``), optional ``normals`` (uploaded as RGBA32F and cleaned in
    the shader) and optional ``noise`` tile (uploaded as RG32F; default the
    tile ``params.noise`` asks for). Raises ``RuntimeError`` when no OpenGL 4.3
    EGL context can be created (see :func:`gl_available`).
    """
    return GLSLHBAO(bugs=bugs).run(depth, camera, params, normals=normals, noise=noise, stages=stages)


@own_errstate
def run_glsl_blur(ao, depth, params: BlurParams | None = None, *, normals=None, camera=None,
                  background_depth=math.inf, **deprecated) -> np.ndarray:
    """Run the GLSL port of :func:`hbao_ref.blur.cross_bilateral_blur`; returns ``(H, W)`` float32.

    Same arguments and meaning as the NumPy function (``params``, background rule, border modes,
    the geometry terms with their ``normals``/``camera``, the deprecated keyword form); ``ao`` and
    ``depth`` are uploaded as R32F textures (normals as RGB32F, normalised on the host) and every
    weight is computed in the shader (``blur.comp``) in float32. Conventions: ``docs/conventions.md``.
    """
    from .._blur_geometry import geometry as _geometry  # validation and the deprecated keyword form: host-side only
    from .._blur_inputs import options as _options

    p, bd = _options(params, deprecated, background_depth)
    a = np.asarray(ao)
    z = np.asarray(depth)
    for name, x in (("ao", a), ("depth", z)):
        if x.ndim != 2 or x.size == 0 or x.dtype.kind not in "biuf" or (name == "depth" and x.dtype.kind == "b"):
            raise ValueError(f"{name} must be a non-empty 2-D real array, got dtype {x.dtype}, shape {x.shape}")
    if a.shape != z.shape:
        raise ValueError(f"ao has shape {a.shape} but depth has shape {z.shape}")
    with np.errstate(over="ignore", invalid="ignore"):
        z32 = z.astype(np.float32)
        a32 = a.astype(np.float32)
        valid = np.isfinite(z32) & (z32 > 0) & (z32 < np.float32(bd) if math.isfinite(np.float32(bd)) else True)
    if np.any(~np.isfinite(a32) & valid):
        raise ValueError("ao must be finite where depth is valid")
    H, W = z.shape
    geo = _geometry(p, normals, camera, valid, np.dtype(np.float32))  # checks; unit normals, 0 at background
    ctx = _context()
    prog = _program("blur.comp")
    res = []
    try:
        t_depth = _texture(ctx, z32, 1)
        t_ao = _texture(ctx, np.where(valid, a32, 0), 1)
        out = ctx.buffer(reserve=H * W * 4)
        res += [t_depth, t_ao, out]
        if geo is not None:
            t_n = _texture(ctx, np.stack(geo.n, axis=-1), 3)
            res.append(t_n)
            t_n.use(2)
            ax, bx, ay, by = camera.unproject_coefficients() if geo.plane else (0.0, 0.0, 0.0, 0.0)
            cxy = (camera.cx, camera.cy) if geo.plane else (0.0, 0.0)
            for name, value in dict(u_normals=2, u_use_normal=int(geo.power > 0), u_normal_power=geo.power,
                                    u_use_plane=int(geo.plane), u_c=cxy, u_unproject=(ax, bx, ay, by)).items():
                _set(prog, name, value)
        else:
            _set(prog, "u_use_normal", 0)
            _set(prog, "u_use_plane", 0)
        sigma = p.effective_sigma_spatial
        bgd = _float32_or_inf(bd)
        common = dict(u_ao=0, u_depth=1, u_size=(W, H), u_radius=p.radius_px,
                      u_inv_two_sigma2=1.0 / (2.0 * sigma * sigma), u_use_range=int(math.isfinite(p.sigma_range)),
                      u_relative=int(p.range_mode == "relative"),
                      u_sigma_range=p.sigma_range if math.isfinite(p.sigma_range) else 0.0,
                      u_nearest=int(p.border == "nearest"), u_has_bg_depth=int(math.isfinite(bgd)),
                      u_bg_depth=bgd if math.isfinite(bgd) else 0.0)
        for name, value in common.items():
            _set(prog, name, value)
        t_depth.use(1)
        groups = (-(-W // _GROUP), -(-H // _GROUP), 1)
        out.bind_to_storage_buffer(0)
        if p.separable:
            t_ao.use(0)
            _set(prog, "u_mode", 0)
            prog.run(*groups)
            ctx.finish()
            # The X pass's output becomes the Y pass's input texture (copied on the device).
            t_x = ctx.texture((W, H), 1, dtype="f4")
            res.append(t_x)
            t_x.write(out)
            import moderngl

            t_x.filter = (moderngl.NEAREST, moderngl.NEAREST)
            t_x.use(0)
            _set(prog, "u_mode", 1)
        else:
            t_ao.use(0)
            _set(prog, "u_mode", 2)
        prog.run(*groups)
        ctx.finish()
        return np.frombuffer(out.read(), dtype=np.float32).reshape(H, W).copy()
    finally:
        for r in res:
            r.release()
