"""Runner for the independent HBAO+-lineage ports in this folder (third-party style, GLSL 4.30).

The shaders follow the public sources of nvpro-samples/gl_ssao (``hbao.frag.glsl`` classic and
cache-aware, ``viewnormal.frag.glsl``, ``hbao_deinterleave.frag.glsl``,
``hbao_reinterleave.frag.glsl``, host code ``ssao.cpp``) and NVIDIAGameWorks/HBAOPlus 4.0
(``CoarseAO_PS.hlsl``, ``ReconstructNormal_PS.hlsl``, ``DeinterleaveDepth_PS.hlsl``,
``ReinterleaveAO_PS.hlsl``, constants ``ConstantBuffers.cpp``); each shader's header lists the
steps it follows. They know nothing of hbao-ref: this module plays the host (it fills the uniforms
the way the two hosts do, from a GL projection matrix and the radius) and hands back the AO image
together with the shader's own noise, converted with :func:`hbao_ref.noise.noise_from_cos_sin`.

Storage formats. ``formats`` picks the texel format of each intermediate the hosts store:
``"normals"`` (``"f4"`` RGBA32F or ``"f1"`` RGBA8 as both hosts do), ``"ao"`` (``"f4"``,
``"f2"`` half floats as gl_ssao's RG16F, ``"f1"`` R8 as HBAO+'s AO layers) and ``"depth_layers"``
(``"f4"`` or ``"f2"``, HBAO+'s default FP16 view depths). The default is float32 everywhere, which
is what the oracle is compared with; :data:`HOST_FORMATS` are the hosts' defaults.

Conventions: docs/conventions.md (the oracle's); the ports keep their own frames (gl_ssao: GL, row 0
at the bottom, so the depth is uploaded flipped; HBAO+: D3D, row 0 at the top).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hbao_ref.noise import noise_from_cos_sin
from hbao_ref.ports.glsl import _context

HERE = Path(__file__).resolve().parent
FLOAT_FORMATS = {"normals": "f4", "ao": "f4", "depth_layers": "f4"}
#: The hosts' default storage formats (ssao.cpp: RGBA8 view normals, RG16F AO with its blur,
#: R32F depth layers; HBAO+: FP16 view depths, RGBA8 normals, R8 AO layers).
HOST_FORMATS = {"gl_ssao": {"normals": "f1", "ao": "f2", "depth_layers": "f4"},
                "hbao_plus": {"normals": "f1", "ao": "f1", "depth_layers": "f2"}}
#: Deliberate bugs (``#define``) for the negative controls.
BUGS = ("BROKEN_NO_NDOTV_BIAS", "BROKEN_FULL_RADIUS", "BROKEN_HALF_RADIUS", "BROKEN_NO_SMALL_SCALE_DOUBLE")

_programs: dict = {}


def _source(name: str, defines=()) -> str:
    text = (HERE / name).read_text(encoding="utf-8")
    head, rest = text.split("\n", 1)
    return head + "\n" + "".join(f"#define {d} 1\n" for d in defines) + rest


def _program(frag: str, defines=()):
    key = (frag, tuple(sorted(defines)))
    if key not in _programs:
        ctx = _context()
        _programs[key] = ctx.program(vertex_shader=_source("fullscreen.vert"), fragment_shader=_source(frag, defines))
    return _programs[key]


def _set(prog, name, value):
    if name in prog:
        prog[name].value = value


def _tex(ctx, size, components, dtype, data=None, *, repeat=False):
    import moderngl

    t = ctx.texture(size, components, data, dtype=dtype, alignment=1)
    t.filter = (moderngl.NEAREST, moderngl.NEAREST)
    t.repeat_x = t.repeat_y = repeat
    return t


def _read(tex, components, dtype) -> np.ndarray:
    raw = tex.read(alignment=1)
    w, h = tex.size
    if dtype == "f4":
        a = np.frombuffer(raw, np.float32)
    elif dtype == "f2":
        a = np.frombuffer(raw, np.float16).astype(np.float32)
    else:
        a = np.frombuffer(raw, np.uint8).astype(np.float32) / 255.0
    return a.reshape(h, w, components)


def _draw(ctx, prog, fbo, viewport):
    import moderngl

    fbo.use()
    ctx.viewport = viewport
    vao = ctx.vertex_array(prog, [])
    vao.render(moderngl.TRIANGLES, vertices=3)
    vao.release()


# ----------------------------------------------------------------------------- noise
def _mt19937(seed: int, n: int) -> np.ndarray:
    """``n`` raw outputs of std::mt19937 seeded with ``seed`` (NumPy's RandomState is the same generator)."""
    return np.random.RandomState(seed).randint(0, 2**32, size=n, dtype=np.uint64)


def gl_ssao_jitters() -> np.ndarray:
    """ssao.cpp ``initMisc``: a default-seeded std::mt19937, per element ``Angle = 2 pi Rand1 / 8``,
    ``(cos, sin, Rand2, 0)`` in float32; element ``i`` is texel ``(i % 4, i / 4)`` of the 4x4 random
    texture and the jitter of layer ``i``."""
    r = (_mt19937(5489, 32).astype(np.float64) / 4294967296.0).astype(np.float32).reshape(16, 2)
    ang = (np.float32(2 * np.pi) * r[:, 0] / np.float32(8.0)).astype(np.float32)
    return np.stack([np.cos(ang), np.sin(ang), r[:, 1], np.zeros(16, np.float32)], axis=-1).astype(np.float32)


def snorm16(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ssao.cpp's ``(signed short)(32768 * x)`` upload to RGBA16_SNORM, and what the shader reads back."""
    s = np.clip(np.trunc(values.astype(np.float64) * 32768.0), -32768, 32767).astype(np.int16)
    return s, np.maximum(s.astype(np.float64) / 32767.0, -1.0)


def hbao_plus_jitters(seed: int = 2008) -> np.ndarray:
    """HBAO+'s layout (RandomTexture.cpp): per slice ``angle = 2 pi r1 / NUM_DIRECTIONS``,
    ``(cos, sin, r2, r3)``; slice ``i`` = offset ``(i % 4, i / 4)``. The random numbers are a
    Mersenne twister's (``seed``), not the SDK's table: the noise is handed to the oracle anyway."""
    r = (_mt19937(seed, 48).astype(np.float64) / 4294967296.0).astype(np.float32).reshape(16, 3)
    ang = (np.float32(2.0 * 3.14159265) * r[:, 0] / np.float32(8.0)).astype(np.float32)
    return np.stack([np.cos(ang), np.sin(ang), r[:, 1], r[:, 2]], axis=-1).astype(np.float32)


# ----------------------------------------------------------------------------- gl_ssao
def _gl_ssao_proj(camera, near, far):
    """ssao.cpp ``prepareHbaoData``: projInfo and projScale from the GL projection matrix."""
    m = camera.projection_matrix(near=near, far=far)  # row-major; glm's P[4*c + r] = m[r, c]
    if camera.ortho:
        info = (2 / m[0, 0], 2 / m[1, 1], -(1 + m[0, 3]) / m[0, 0], -(1 - m[1, 3]) / m[1, 1])
    else:
        info = (2 / m[0, 0], 2 / m[1, 1], -(1 - m[0, 2]) / m[0, 0], -(1 + m[1, 2]) / m[1, 1])
    proj_scale = camera.height / info[1] if camera.ortho else camera.height / ((1.0 / m[1, 1]) * 2.0)
    return info, proj_scale


def run_gl_ssao(depth, camera, *, radius, near, far, intensity=1.5, bias=0.1, deinterleaved=False,
                formats=None, bugs=(), random_texture="snorm16"):
    """Run gl_ssao's HBAO (classic or cache-aware) on linear depth (background: non-finite).

    Returns ``(ao, noise)``: the ``(H, W)`` AO image (row 0 at the top, float64) and the shader's
    own noise as hbao-ref's ``(4, 4, 2)`` tile (:func:`noise_from_cos_sin`). The background is
    given the far plane's depth, as gl_ssao's linearised cleared depth buffer has.
    ``random_texture`` is the classic path's noise format: ``"snorm16"`` (the host's RGBA16_SNORM,
    ``(signed short)(32768 x)``) or ``"float"`` (RGBA32F, the float32 values).
    """
    fm = dict(FLOAT_FORMATS, **(formats or {}))
    H, W = camera.shape
    if H % 4 or W % 4:
        raise ValueError("this runner's noise mapping assumes W and H multiples of 4")
    ctx = _context()
    z = np.where(np.isfinite(depth) & (depth > 0), depth, far).astype(np.float32)
    z_gl = np.ascontiguousarray(z[::-1])  # GL: row 0 at the bottom
    info, proj_scale = _gl_ssao_proj(camera, near, far)
    R = float(radius)
    uni = dict(u_proj_info=tuple(map(float, info)), u_proj_ortho=int(camera.ortho),
               u_radius_to_screen=R * 0.5 * proj_scale, u_neg_inv_r2=-1.0 / (R * R),
               u_ndotv_bias=min(max(0.0, bias), 1.0), u_ao_multiplier=1.0 / (1.0 - min(max(0.0, bias), 1.0)),
               u_pow_exponent=max(intensity, 0.0), u_inv_full_res=(1.0 / W, 1.0 / H))
    jit = gl_ssao_jitters()
    res = []
    try:
        t_depth = _tex(ctx, (W, H), 1, "f4", z_gl.tobytes())
        res.append(t_depth)
        if not deinterleaved:
            if random_texture == "snorm16":
                s16, decoded = snorm16(jit)
                t_rand = _tex(ctx, (4, 4), 4, "ni2", s16.tobytes(), repeat=True)
            else:
                decoded = jit.astype(np.float64)
                t_rand = _tex(ctx, (4, 4), 4, "f4", jit.tobytes(), repeat=True)
            out = _tex(ctx, (W, H), 2, fm["ao"])
            fbo = ctx.framebuffer([out])
            res += [t_rand, out, fbo]
            prog = _program("gl_ssao_classic.frag", bugs)
            for k, v in uni.items():
                _set(prog, k, v)
            _set(prog, "u_depth", 0)
            _set(prog, "u_random", 1)
            t_depth.use(0)
            t_rand.use(1)
            _draw(ctx, prog, fbo, (0, 0, W, H))
            ao = _read(out, 2, fm["ao"])[..., 0][::-1]
            baked = decoded.reshape(4, 4, 4)[::-1]  # texel (x, y_gl) -> hbao-ref row 3 - y_gl
            return ao.astype(np.float64), noise_from_cos_sin(baked, 8)
        qw, qh = (W + 3) // 4, (H + 3) // 4
        # view normals (viewnormal.frag.glsl)
        t_n = _tex(ctx, (W, H), 4, fm["normals"])
        fbo_n = ctx.framebuffer([t_n])
        res += [t_n, fbo_n]
        prog = _program("gl_ssao_viewnormal.frag")
        for k, v in uni.items():
            _set(prog, k, v)
        t_depth.use(0)
        _draw(ctx, prog, fbo_n, (0, 0, W, H))
        layers = _deinterleave(ctx, t_depth, W, H, fm["depth_layers"], res)
        prog = _program("gl_ssao_cacheaware.frag", bugs)
        for k, v in uni.items():
            _set(prog, k, v)
        _set(prog, "u_inv_quarter_res", (1.0 / qw, 1.0 / qh))
        _set(prog, "u_layer_depth", 0)
        _set(prog, "u_view_normal", 1)
        ao_layers = []
        for i in range(16):
            out = _tex(ctx, (qw, qh), 2, fm["ao"])
            fbo = ctx.framebuffer([out])
            res += [out, fbo]
            _set(prog, "u_offset", (i % 4 + 0.5, i // 4 + 0.5))
            _set(prog, "u_jitter", tuple(map(float, jit[i])))
            layers[i].use(0)
            t_n.use(1)
            _draw(ctx, prog, fbo, (0, 0, qw, qh))
            ao_layers.append(_read(out, 2, fm["ao"])[..., 0])
        ao = _reinterleave(ctx, ao_layers, W, H, 1.0, res)[::-1]
        baked = jit.reshape(4, 4, 4)[::-1]
        return ao.astype(np.float64), noise_from_cos_sin(baked, 8)
    finally:
        for r in res:
            r.release()


def _deinterleave(ctx, t_depth, W, H, layer_dtype, res):
    """hbao_deinterleave / DeinterleaveDepth_PS: 16 quarter-res layers, two draws of 8 targets."""
    qw, qh = (W + 3) // 4, (H + 3) // 4
    prog = _program("deinterleave.frag")
    layers = [_tex(ctx, (qw, qh), 1, layer_dtype) for _ in range(16)]
    res += layers
    for first in (0, 8):
        fbo = ctx.framebuffer(layers[first:first + 8])
        res.append(fbo)
        _set(prog, "u_info", (first % 4 + 0.5, first // 4 + 0.5, 1.0 / W, 1.0 / H))
        t_depth.use(0)
        _draw(ctx, prog, fbo, (0, 0, qw, qh))
    return layers


def _reinterleave(ctx, ao_layers, W, H, power, res):
    qh, qw = ao_layers[0].shape
    arr = ctx.texture_array((qw, qh, 16), 1, np.stack(ao_layers).astype(np.float32).tobytes(), dtype="f4")
    import moderngl

    arr.filter = (moderngl.NEAREST, moderngl.NEAREST)
    out = _tex(ctx, (W, H), 1, "f4")
    fbo = ctx.framebuffer([out])
    res += [arr, out, fbo]
    prog = _program("reinterleave.frag")
    _set(prog, "u_pow_exponent", float(power))
    arr.use(0)
    _draw(ctx, prog, fbo, (0, 0, W, H))
    return _read(out, 1, "f4")[..., 0]


def gl_ssao_blur(ao, depth, *, far, sharpness=40.0, fmt="f4"):
    """gl_ssao's blur (``gl_ssao_blur.frag``, hbao_blur.frag.glsl) of an AO image (row 0 at the top) over
    its linear depth: the X pass into an (AO, z) target of ``fmt`` (the host's RG16F is ``"f2"``),
    then the Y pass. The host's sharpness is ``blurSharpness / meters2viewspace`` (ssao.cpp 161 and
    799: 40). Background pixels carry the far plane's depth, as the host's linearised depth does."""
    ctx = _context()
    H, W = depth.shape
    z = np.where(np.isfinite(depth) & (depth > 0), depth, far)
    src = np.ascontiguousarray(np.stack([ao, z], -1)[::-1].astype(np.float32))
    res = []
    try:
        import moderngl

        t0 = ctx.texture((W, H), 2, src.astype(np.float16 if fmt == "f2" else np.float32).tobytes(), dtype=fmt)
        t1 = _tex(ctx, (W, H), 2, fmt)
        t2 = _tex(ctx, (W, H), 2, "f4")
        for t in (t0, t1):
            t.filter = (moderngl.NEAREST, moderngl.NEAREST)
            t.repeat_x = t.repeat_y = False
        f1, f2 = ctx.framebuffer([t1]), ctx.framebuffer([t2])
        res += [t0, t1, t2, f1, f2]
        prog = _program("gl_ssao_blur.frag")
        _set(prog, "u_sharpness", float(sharpness))
        _set(prog, "u_inv_res_dir", (1.0 / W, 0.0))
        t0.use(0)
        _draw(ctx, prog, f1, (0, 0, W, H))
        _set(prog, "u_inv_res_dir", (0.0, 1.0 / H))
        t1.use(0)
        _draw(ctx, prog, f2, (0, 0, W, H))
        return _read(t2, 2, "f4")[..., 0][::-1].astype(np.float64)
    finally:
        for r in res:
            r.release()


# ----------------------------------------------------------------------------- HBAO+
def run_hbao_plus(depth, camera, *, radius, far, bias=0.1, power=2.0, small_scale_ao=1.0, large_scale_ao=1.0,
                  formats=None, bugs=(), jitter_seed=2008):
    """Run the HBAO+ 4.0 port (reconstructed normals, 4x4 deinterleaved, no blur) on linear depth.

    Returns ``(ao, noise)`` as :func:`run_gl_ssao`. Perspective only: HBAO+'s UVToView always
    multiplies by the view depth, and it ignores an off-centre principal point.
    """
    if camera.ortho:
        raise ValueError("HBAO+ has no orthographic path")
    fm = dict(FLOAT_FORMATS, **(formats or {}))
    H, W = camera.shape
    if H % 4 or W % 4:
        raise ValueError("this runner's noise mapping assumes W and H multiples of 4")
    ctx = _context()
    z = np.ascontiguousarray(np.where(np.isfinite(depth) & (depth > 0), depth, far).astype(np.float32))
    m = camera.projection_matrix(near=0.05, far=far)
    tan_x, tan_y = 1.0 / m[0, 0], 1.0 / m[1, 1]  # GetTanHalfFovX/Y
    R = max(float(radius), 1e-6)
    b = min(max(bias, 0.0), 0.5)
    scale = 1.0 / (1.0 - b)
    uni = dict(u_uv_to_view_a=(2.0 * tan_x, -2.0 * tan_y), u_uv_to_view_b=(-tan_x, tan_y),
               u_inv_full_res=(1.0 / W, 1.0 / H), u_radius_to_screen=R * 0.5 / tan_y * H,
               u_neg_inv_r2=-1.0 / (R * R), u_ndotv_bias=b,
               u_small_scale_amount=min(max(small_scale_ao, 0.0), 2.0) * scale * 2.0,
               u_large_scale_amount=min(max(large_scale_ao, 0.0), 2.0) * scale)
    pw = min(max(power, 1.0), 4.0)
    jit = hbao_plus_jitters(jitter_seed)
    qw, qh = (W + 3) // 4, (H + 3) // 4
    res = []
    try:
        t_depth = _tex(ctx, (W, H), 1, "f4", z.tobytes())
        t_n = _tex(ctx, (W, H), 4, fm["normals"])
        fbo_n = ctx.framebuffer([t_n])
        res += [t_depth, t_n, fbo_n]
        prog = _program("hbao_plus_normal.frag")
        for k, v in uni.items():
            _set(prog, k, v)
        t_depth.use(0)
        _draw(ctx, prog, fbo_n, (0, 0, W, H))
        layers = _deinterleave(ctx, t_depth, W, H, fm["depth_layers"], res)
        prog = _program("hbao_plus_coarse.frag", bugs)
        for k, v in uni.items():
            _set(prog, k, v)
        _set(prog, "u_inv_quarter_res", (1.0 / qw, 1.0 / qh))
        _set(prog, "u_layer_depth", 0)
        _set(prog, "u_normal", 1)
        ao_layers = []
        for i in range(16):
            out = _tex(ctx, (qw, qh), 1, fm["ao"])
            fbo = ctx.framebuffer([out])
            res += [out, fbo]
            _set(prog, "u_offset", (i % 4 + 0.5, i // 4 + 0.5))
            _set(prog, "u_jitter", tuple(map(float, jit[i])))
            layers[i].use(0)
            t_n.use(1)
            _draw(ctx, prog, fbo, (0, 0, qw, qh))
            ao_layers.append(_read(out, 1, fm["ao"])[..., 0])
        ao = _reinterleave(ctx, ao_layers, W, H, pw, res)
        # D3D frame: slice (i % 4) * 4 + j % 4 is hbao-ref's texel (i % 4, j % 4); its screen step
        # (cos a, sin a) has y downwards, hbao-ref's (cos t, -sin t): t = -a.
        baked = jit.reshape(4, 4, 4).astype(np.float64).copy()
        baked[..., 1] *= -1.0
        return ao.astype(np.float64), noise_from_cos_sin(baked, 8)
    finally:
        for r in res:
            r.release()


def hbao_plus_blur(ao, depth, *, far, sharpness=16.0, power=1.0, fmt="f4", variants=(), profile=None):
    """HBAO+'s blur (``hbao_plus_blur.frag``) of an AO image over its view depth: the reinterleaved
    (AO, z) pairs (the host's R16G16_FLOAT is ``fmt="f2"``), BlurX into ``fmt``, then BlurY with
    ``pow(saturate(AO), power)`` (HBAO+ applies its PowExponent there when the blur is on). The
    host's sharpness is ``Sharpness / MetersToViewSpaceUnits`` (ConstantBuffers.cpp 34-35; default 16).
    ``variants``: ``"VARIANT_NO_DEPTH_SLOPE"``, ``"VARIANT_POINT_TAPS"`` (hbao_plus_blur.frag). ``profile``:
    an enabled SharpnessProfile, ``(ForegroundSharpnessScale, ForegroundViewDepth, BackgroundViewDepth)``,
    set up as SetBlurConstants does (ConstantBuffers.cpp 20-26) and compiled with ENABLE_SHARPNESS_PROFILE."""
    ctx = _context()
    H, W = depth.shape
    z = np.where(np.isfinite(depth) & (depth > 0), depth, far)
    src = np.ascontiguousarray(np.stack([ao, z], -1).astype(np.float16 if fmt == "f2" else np.float32))
    res = []
    try:
        t0 = _tex(ctx, (W, H), 2, fmt, src.tobytes())
        t1 = _tex(ctx, (W, H), 2, fmt)
        t2 = _tex(ctx, (W, H), 2, "f4")
        f1, f2 = ctx.framebuffer([t1]), ctx.framebuffer([t2])
        res += [t0, t1, t2, f1, f2]
        if profile is not None:
            variants = (*variants, "ENABLE_SHARPNESS_PROFILE")
        prog = _program("hbao_plus_blur.frag", variants)
        _set(prog, "u_sharpness", float(sharpness))
        if profile is not None:
            d0 = max(float(profile[1]), 0.0)
            _set(prog, "u_sharpness0", float(sharpness) * max(float(profile[0]), 0.0))
            _set(prog, "u_view_depth0", d0)
            _set(prog, "u_view_depth1", max(float(profile[2]), d0 + 1e-6))
        _set(prog, "u_pow_exponent", float(power))
        _set(prog, "u_pass", 0)
        t0.use(0)
        _draw(ctx, prog, f1, (0, 0, W, H))
        _set(prog, "u_pass", 1)
        t1.use(0)
        _draw(ctx, prog, f2, (0, 0, W, H))
        return _read(t2, 2, "f4")[..., 0].astype(np.float64)
    finally:
        for r in res:
            r.release()


# ----------------------------------------------------------------------------- scenes
def bunny_perspective():
    """``(depth, camera, near, far)`` of data/bunny (320x240, background non-finite)."""
    import json

    from hbao_ref.io import load_camera, read_depth

    root = HERE.parents[1] / "data" / "bunny"
    camera = load_camera(root / "camera.json").camera
    depth = read_depth(root / "depth.exr", camera=camera)
    cam = json.loads((root / "camera.json").read_text())
    return np.asarray(depth, np.float64), camera, float(cam["near"]), float(cam["far"])


def bunny_orthographic(width=320, height=240):
    """The bunny's triangles (data/bunny/scene.npz) seen by an orthographic camera along the same
    view axis, ray cast with Embree: ``(depth, camera, near, far)``."""
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh
    from hbao_ref import Camera

    sc = np.load(HERE.parents[1] / "data" / "bunny" / "scene.npz")
    tri = sc["triangles"].reshape(-1, 3)
    w2e = sc["world_to_eye"]
    eye = (np.c_[tri, np.ones(len(tri))] @ w2e.T)[:, :3].reshape(-1, 3, 3)
    obj = eye[sc["labels"] == list(sc["label_names"]).index("object")].reshape(-1, 3)
    lo, hi = obj.min(0), obj.max(0)
    # the orthographic eye: centred on the bunny, its image plane 0.5 in front of it
    eye = eye - np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2] + 0.5])
    view_h = 1.6 * max(hi[1] - lo[1], (hi[0] - lo[0]) * height / width)
    cam = Camera.orthographic(view_h, width, height)
    xs, ys = cam.pixel_centers()
    X = (xs - cam.cx) / cam.fx
    Y = -(ys - cam.cy) / cam.fy
    orig = np.stack([X, Y, np.zeros_like(X)], -1).reshape(-1, 3)
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, eye.astype(np.float32))
    dirs = np.tile(np.array([[0.0, 0.0, -1.0]], np.float32), (len(orig), 1))
    hit = scene.run(orig.astype(np.float32), dirs, output=1)
    prim = hit["primID"].astype(np.int64)
    depth = np.full(len(orig), np.inf)
    ok = prim >= 0
    t = eye[prim[ok]].astype(np.float64)
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    # exact plane intersection along -Z from the origin: Z = (n . v0 - nx X - ny Y) / nz
    o = orig[ok].astype(np.float64)
    Z = (np.einsum("ij,ij->i", n, t[:, 0]) - n[:, 0] * o[:, 0] - n[:, 1] * o[:, 1]) / n[:, 2]
    depth[ok] = -Z
    far = float(depth[ok].max() + 10.0)
    return depth.reshape(height, width), cam, 0.01, far


# ----------------------------------------------------------------------------- metrics
def compare(port, ref, depth):
    """``(rmse, fraction of foreground pixels off by > 1e-2, max abs)`` over the foreground."""
    fg = np.isfinite(depth) & (depth > 0)
    d = (np.asarray(port, np.float64) - np.asarray(ref, np.float64))[fg]
    return float(np.sqrt(np.mean(d * d))), float(np.mean(np.abs(d) > 1e-2)), float(np.max(np.abs(d)))


# ----------------------------------------------------------------------------- storage-format costs
def format_costs(radius=0.25):
    """Rows ``(port, view, format, rmse vs the same port in float32, fraction > 1e-2, max)``: what each
    host storage format costs by itself (``python tests/ports/lineage.py`` prints them)."""
    rows = []
    for view in ("perspective", "orthographic"):
        d, cam, near, far = bunny_perspective() if view == "perspective" else bunny_orthographic()
        for port, dein in (("gl_ssao", False), ("gl_ssao_cacheaware", True)):
            base, _ = run_gl_ssao(d, cam, radius=radius, near=near, far=far, deinterleaved=dein)
            variants = [("RG16F AO", dict(formats={"ao": "f2"}))]
            if dein:
                variants.append(("RGBA8 normals", dict(formats={"normals": "f1"})))
            else:
                fl, _ = run_gl_ssao(d, cam, radius=radius, near=near, far=far, random_texture="float")
                rows.append((port, view, "RGBA16_SNORM noise (vs RGBA32F noise)", *compare(base, fl, d)))
                blurred = gl_ssao_blur(base, d, far=far)
                rows.append((port, view, "RG16F (AO, z) into and between the blur passes (blurred image)",
                             *compare(gl_ssao_blur(base, d, far=far, fmt="f2"), blurred, d)))
            variants.append(("all host formats", dict(formats=HOST_FORMATS["gl_ssao"])))
            for label, kw in variants:
                a, _ = run_gl_ssao(d, cam, radius=radius, near=near, far=far, deinterleaved=dein, **kw)
                rows.append((port, view, label, *compare(a, base, d)))
        if view == "perspective":
            base, _ = run_hbao_plus(d, cam, radius=radius, far=far)
            for label, fmt in (("FP16 depth layers", {"depth_layers": "f2"}), ("RGBA8 normals", {"normals": "f1"}),
                               ("R8 AO layers", {"ao": "f1"}), ("all host formats", HOST_FORMATS["hbao_plus"])):
                a, _ = run_hbao_plus(d, cam, radius=radius, far=far, formats=fmt)
                rows.append(("hbao_plus", view, label, *compare(a, base, d)))
    return rows


if __name__ == "__main__":
    import sys

    sys.path.insert(0, str(HERE))
    print("| port | view | storage format | RMSE | pixels > 1e-2 | max abs |")
    print("|---|---|---|---|---|---|")
    for port, view, label, rmse, frac, mx in format_costs():
        print(f"| {port} | {view} | {label} | {rmse:.2g} | {100 * frac:.2g} % | {mx:.2g} |")
