"""Tests of hbao_ref.io: file formats, channel discovery, encodings, camera files, atomic writes.

Hardware depth is built here independently of the converter under test: eye-space
points are pushed through a 4x4 projection matrix (``Camera.projection_matrix`` or a
textbook matrix written out below) with a matmul and a divide by ``w``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import OpenEXR
import pytest

from hbao_ref import Camera
from hbao_ref import io as hio
from hbao_ref.io import InputError

H, W = 24, 32
HALF_RTOL = 2.0**-10  # float16 has an 11-bit significand: relative rounding error <= 2^-11


# ------------------------------------------------------------------------------ helpers
def _hdr():
    return {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}


def write_multipart(path, parts):
    """parts: list of (part name, {channel: array})."""
    OpenEXR.File([OpenEXR.Part(_hdr(), {k: np.ascontiguousarray(v) for k, v in ch.items()}, name=n) for n, ch in parts]).write(
        str(path)
    )


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def facing_normals(rng, camera, depth):
    """Random unit eye-space normals facing the camera (n . V / |V| > 0.16)."""
    n = rng.normal(size=camera.shape + (3,))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    if camera.ortho:
        v = np.broadcast_to([0.0, 0.0, 1.0], n.shape)
    else:
        v = -camera.eye_positions(depth)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    s = np.sign(np.sum(n * v, axis=-1, keepdims=True))
    s[s == 0] = 1
    n = n * s + 0.2 * v  # keep away from grazing angles, where quantisation could flip the side
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def no_temp_files(directory):
    return [p.name for p in Path(directory).iterdir() if ".tmp" in p.name]


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


@pytest.fixture
def cam():
    # off-centre principal point, non-square pixels: exercises the general unprojection
    return Camera.from_intrinsics(30.0, 28.0, 15.3, 12.9, W, H)


@pytest.fixture
def ocam():
    return Camera.orthographic(4.0, W, H)


def assert_names(exc, *words):
    msg = str(exc.value)
    for w in words:
        assert str(w) in msg, f"{w!r} not in message: {msg}"


# ------------------------------------------------------------------------------ EXR round trips
@pytest.mark.parametrize("half", [False, True])
def test_exr_roundtrip(tmp_path, rng, half):
    z = rng.uniform(0.5, 100.0, (H, W))
    z[0, 0] = np.inf
    n = rng.normal(size=(H, W))
    p = tmp_path / "a.exr"
    hio.write_exr(p, {"Z": z, "N.X": n}, half=half)
    got = hio.read_exr(p)
    assert set(got) == {"Z", "N.X"}
    assert got["Z"].dtype == (np.float16 if half else np.float32)
    if half:
        np.testing.assert_allclose(got["Z"][1:].astype(np.float64), z[1:], rtol=HALF_RTOL)
    else:
        np.testing.assert_array_equal(got["Z"], z.astype(np.float32))
    assert np.isposinf(got["Z"][0, 0])
    assert no_temp_files(tmp_path) == []


def test_write_exr_non_contiguous_input(tmp_path, rng):
    # the bindings write a strided view wrongly; write_exr must make it contiguous
    a = rng.uniform(size=(H, 2 * W)).astype(np.float32)
    p = tmp_path / "nc.exr"
    hio.write_exr(p, {"Y": a[:, ::2]})
    np.testing.assert_array_equal(hio.read_exr(p)["Y"], a[:, ::2])


@pytest.mark.parametrize("half", [False, True])
def test_read_depth_linear_and_background(tmp_path, rng, cam, half):
    d = rng.uniform(0.5, 50.0, cam.shape)
    stored = d.copy()
    stored[0, :4] = [1e10, 0.0, -1.0, np.nan]  # Blender sky, zero, negative, NaN
    p = tmp_path / "d.exr"
    hio.write_exr(p, {"Z": stored}, half=half)
    got = hio.read_depth(p, camera=cam)
    assert got.dtype == np.float64 and got.shape == cam.shape
    assert np.all(np.isposinf(got[0, :4]))
    rtol = HALF_RTOL if half else 1e-7
    np.testing.assert_allclose(got[1:], d[1:], rtol=rtol)


@pytest.mark.parametrize("half", [False, True])
def test_normals_roundtrip(tmp_path, rng, cam, half):
    d = rng.uniform(1.0, 10.0, cam.shape)
    n = facing_normals(rng, cam, d)
    p = tmp_path / "n.exr"
    hio.write_exr(p, {"N.X": n[..., 0], "N.Y": n[..., 1], "N.Z": n[..., 2]}, half=half)
    got = hio.read_normals(p, depth=d, camera=cam)
    assert got.shape == cam.shape + (3,)
    np.testing.assert_allclose(np.linalg.norm(got, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(got, n, atol=2e-3 if half else 1e-6)


@pytest.mark.parametrize("half", [False, True])
def test_ao_exr_single_grey_channel(tmp_path, rng, half):
    ao = rng.uniform(size=(H, W))
    ao[0, 0], ao[0, 1] = 0.0, 1.0
    p = tmp_path / "ao.exr"
    hio.write_ao_exr(p, ao, half=half)
    f = OpenEXR.File(str(p), separate_channels=True)
    assert len(f.parts) == 1
    assert [c.name for c in f.parts[0].header["channels"]] == ["Y"]
    y = f.parts[0].channels["Y"].pixels
    assert y.dtype == (np.float16 if half else np.float32)
    np.testing.assert_allclose(y.astype(np.float64), ao, rtol=HALF_RTOL if half else 1e-7, atol=1e-7)
    # the RGB(A) interface of the bindings also sees a luminance image
    g = OpenEXR.File(str(p))
    assert list(g.channels()) == ["Y"]


def test_png_preview(tmp_path, rng):
    ao = rng.uniform(size=(H, W))
    p = tmp_path / "ao.png"
    hio.write_png(p, ao)
    back = iio.imread(p, plugin="pillow")
    assert back.dtype == np.uint8 and back.shape == (H, W)
    np.testing.assert_array_equal(back, np.rint(ao * 255).astype(np.uint8))
    hio.write_png(p, ao, bits=16)
    back = iio.imread(p, plugin="pillow")
    assert back.dtype == np.uint16
    np.testing.assert_array_equal(back, np.rint(ao * 65535).astype(np.uint16))
    rgb = rng.uniform(size=(H, W, 3))
    hio.write_png(p, rgb)
    np.testing.assert_array_equal(iio.imread(p, plugin="pillow"), np.rint(rgb * 255).astype(np.uint8))
    assert no_temp_files(tmp_path) == []


# ------------------------------------------------------------------------------ multipart and discovery
def blender_file(path, d, n_world, *, other_layer=False, half=False):
    """A Blender-like multilayer multipart file: full channel names inside named parts."""
    t = np.float16 if half else np.float32
    z = np.zeros_like(d)
    parts = [
        ("ViewLayer.Combined", {f"ViewLayer.Combined.{c}": z.astype(t) + 0.5 for c in "RGBA"}),
        ("ViewLayer.Depth", {"ViewLayer.Depth.Z": d.astype(t)}),
        ("ViewLayer.Normal", {f"ViewLayer.Normal.{c}": n_world[..., i].astype(t) for i, c in enumerate("XYZ")}),
        ("ViewLayer.Position", {f"ViewLayer.Position.{c}": z.astype(t) + i for i, c in enumerate("XYZ")}),
        ("ViewLayer.Ambient Occlusion", {f"ViewLayer.Ambient Occlusion.{c}": z.astype(t) + 0.7 for c in "RGB"}),
    ]
    if other_layer:
        parts.append(("Other.Depth", {"Other.Depth.Z": (2 * d).astype(t)}))
        parts.append(("Other.Normal", {f"Other.Normal.{c}": -n_world[..., i].astype(t) for i, c in enumerate("XYZ")}))
    write_multipart(path, parts)


@pytest.mark.parametrize("half", [False, True])
def test_blender_multipart_discovery(tmp_path, rng, cam, half):
    d = rng.uniform(1.0, 10.0, cam.shape)
    d[0, 0] = 1e10 if not half else np.inf  # 1e10 overflows half: inf, still background
    n = facing_normals(rng, cam, np.where(d > 1e9, 1.0, d))
    R = random_rotation(rng)
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = [1.0, -2.0, 3.0]
    n_world = n @ R.T
    p = tmp_path / "render.exr"
    blender_file(p, d, n_world, half=half)
    chans = hio.read_exr(p)
    assert "ViewLayer.Depth.Z" in chans and "ViewLayer.Normal.X" in chans and "ViewLayer.Combined.R" in chans
    depth = hio.read_depth(p, camera=cam)
    assert np.isposinf(depth[0, 0])
    np.testing.assert_allclose(depth.ravel()[1:], d.ravel()[1:], rtol=HALF_RTOL if half else 1e-7)
    got = hio.read_normals(p, depth=depth, camera=cam, encoding="world", camera_to_world=M)
    np.testing.assert_allclose(got.reshape(-1, 3)[1:], n.reshape(-1, 3)[1:], atol=3e-3 if half else 1e-6)


def test_multipart_ambiguity_and_explicit_choice(tmp_path, rng, cam):
    d = rng.uniform(1.0, 10.0, cam.shape)
    n = facing_normals(rng, cam, d)
    p = tmp_path / "two_layers.exr"
    blender_file(p, d, n, other_layer=True)
    with pytest.raises(InputError) as e:
        hio.read_depth(p, camera=cam)
    assert_names(e, p, "ambiguous", "ViewLayer.Depth.Z", "Other.Depth.Z")
    with pytest.raises(InputError) as e:
        hio.read_normals(p, depth=d, camera=cam)
    assert_names(e, p, "ambiguous", "ViewLayer.Normal.X", "Other.Normal.X")
    # explicit FILE:CHANNEL wins
    np.testing.assert_allclose(hio.read_depth(f"{p}:Other.Depth.Z", camera=cam), 2 * d, rtol=1e-7)
    np.testing.assert_allclose(hio.read_depth(f"{p}:ViewLayer.Depth.Z", camera=cam), d, rtol=1e-7)
    # normals: a prefix or three names; Other.Normal holds -n (flipped back to face the camera)
    got = hio.read_normals(f"{p}:ViewLayer.Normal", depth=d, camera=cam)
    np.testing.assert_allclose(got, n, atol=1e-6)
    got = hio.read_normals(f"{p}:Other.Normal.X,Other.Normal.Y,Other.Normal.Z", depth=d, camera=cam)
    np.testing.assert_allclose(got, n, atol=1e-6)
    # channel order given explicitly is honoured: swapping X and Y swaps components
    got = hio.read_normals(f"{p}:ViewLayer.Normal.Y,ViewLayer.Normal.X,ViewLayer.Normal.Z", depth=d, camera=cam)
    assert np.allclose(np.abs(got[..., 0]), np.abs(n[..., 1]), atol=1e-6)
    # a channel that does not exist
    with pytest.raises(InputError) as e:
        hio.read_depth(f"{p}:ViewLayer.Depth.W", camera=cam)
    assert_names(e, p, "ViewLayer.Depth.W")


def test_multipart_unqualified_channel_names(tmp_path, rng, cam):
    """Parts whose channels do not carry the part name: names repeat across parts -> qualified."""
    d = rng.uniform(1.0, 10.0, cam.shape)
    n = facing_normals(rng, cam, d)
    p = tmp_path / "stripped.exr"
    write_multipart(
        p,
        [
            ("ViewLayer.Depth", {"Z": d.astype(np.float32)}),
            ("ViewLayer.Normal", {c: n[..., i].astype(np.float32) for i, c in enumerate("XYZ")}),
        ],
    )
    assert set(hio.read_exr(p)) == {"ViewLayer.Depth.Z", "ViewLayer.Normal.X", "ViewLayer.Normal.Y", "ViewLayer.Normal.Z"}
    np.testing.assert_allclose(hio.read_depth(p, camera=cam), d, rtol=1e-7)
    np.testing.assert_allclose(hio.read_normals(p, depth=d, camera=cam), n, atol=1e-6)
    # stereo-like parts with the same channel name: neither is "the" depth; explicit choice works
    q = tmp_path / "stereo.exr"
    write_multipart(q, [("left", {"Z": d.astype(np.float32)}), ("right", {"Z": (3 * d).astype(np.float32)})])
    assert set(hio.read_exr(q)) == {"left.Z", "right.Z"}
    with pytest.raises(InputError) as e:
        hio.read_depth(q, camera=cam)
    assert_names(e, q, "left.Z", "right.Z")
    np.testing.assert_allclose(hio.read_depth(f"{q}:right.Z", camera=cam), 3 * d, rtol=1e-7)
    with pytest.raises(InputError) as e:  # bare "Z" names two channels
        hio.read_depth(f"{q}:Z", camera=cam)
    assert_names(e, q, "left.Z", "right.Z")


@pytest.mark.parametrize(
    "names, expected",
    [
        (["Z"], "Z"),
        (["depth.Z", "R", "G", "B"], "depth.Z"),
        (["ViewLayer.Combined.R", "ViewLayer.Combined.G", "ViewLayer.Depth.Z", "ViewLayer.Position.Z"], "ViewLayer.Depth.Z"),
        (["My Layer.Depth.Z", "My Layer.Normal.Z"], "My Layer.Depth.Z"),
        (["Y"], "Y"),
        (["R"], "R"),
        (["R", "A"], "R"),
    ],
)
def test_find_depth_channel(names, expected):
    assert hio.find_depth_channel(names) == expected


@pytest.mark.parametrize("names", [["Z", "ViewLayer.Depth.Z"], ["a.Depth.Z", "b.Depth.Z"], ["Y", "R"]])
def test_find_depth_channel_ambiguous(names):
    with pytest.raises(InputError) as e:
        hio.find_depth_channel(names, source="f.exr")
    assert_names(e, "f.exr", "ambiguous", *names)


@pytest.mark.parametrize("names", [["R", "G", "B"], ["ViewLayer.Combined.R"], ["A"], []])
def test_find_depth_channel_none(names):
    with pytest.raises(InputError) as e:
        hio.find_depth_channel(names, source="f.exr")
    assert_names(e, "f.exr", "none found", *names)


@pytest.mark.parametrize(
    "names, expected",
    [
        (["N.X", "N.Y", "N.Z"], ("N.X", "N.Y", "N.Z")),
        (["Normal.X", "Normal.Y", "Normal.Z", "R", "G", "B"], ("Normal.X", "Normal.Y", "Normal.Z")),
        (
            ["ViewLayer.Combined.R", "ViewLayer.Combined.G", "ViewLayer.Combined.B", "ViewLayer.Normal.X",
             "ViewLayer.Normal.Y", "ViewLayer.Normal.Z", "ViewLayer.Position.X", "ViewLayer.Position.Y",
             "ViewLayer.Position.Z", "ViewLayer.Depth.Z"],
            ("ViewLayer.Normal.X", "ViewLayer.Normal.Y", "ViewLayer.Normal.Z"),
        ),
        (["R", "G", "B", "A"], ("R", "G", "B")),
    ],
)
def test_find_normal_channels(names, expected):
    assert hio.find_normal_channels(names) == expected


def test_find_normal_channels_errors():
    with pytest.raises(InputError) as e:
        hio.find_normal_channels(["a.Normal.X", "a.Normal.Y", "a.Normal.Z", "b.N.X", "b.N.Y", "b.N.Z"], source="f.exr")
    assert_names(e, "f.exr", "ambiguous", "a.Normal.X,a.Normal.Y,a.Normal.Z", "b.N.X,b.N.Y,b.N.Z")
    with pytest.raises(InputError) as e:
        hio.find_normal_channels(["N.X", "N.Y", "Z"], source="f.exr")  # incomplete group
    assert_names(e, "f.exr", "none found")


def test_parse_spec(tmp_path, rng):
    d = tmp_path / "run:3"
    d.mkdir()
    p = d / "depth.exr"
    hio.write_exr(p, {"Z": rng.uniform(1, 2, (H, W))})
    assert hio.parse_spec(str(p)) == (p, None)
    assert hio.parse_spec(f"{p}:Z") == (p, "Z")
    assert hio.parse_spec(f"{p}:a:b") == (p, "a:b")  # rightmost split that names an existing file
    assert hio.parse_spec(p) == (p, None)  # a Path is never split
    assert hio.parse_spec((p, "Z")) == (p, "Z")
    # a file literally named "depth.exr:Z" next to depth.exr: the suffix names a channel -> split
    weird = d / "depth.exr:Z"
    weird.write_bytes(b"x")
    assert hio.parse_spec(f"{p}:Z") == (p, "Z")
    weird2 = d / "depth.exr:nochannel"
    weird2.write_bytes(b"x")
    assert hio.parse_spec(str(weird2)) == (weird2, None)
    # nothing exists: the whole string is the path
    assert hio.parse_spec(str(tmp_path / "missing.exr:Z")) == (tmp_path / "missing.exr:Z", None)


# ------------------------------------------------------------------------------ depth encodings
NEAR, FAR = 0.5, 60.0


def _zero_to_one(n, f, *, ortho=False, reversed_=False, infinite=False):
    """z rows of textbook [0, 1]-depth projections (D3D / glClipControl ZERO_TO_ONE), OpenGL-style."""
    if ortho:
        return (1.0 / (f - n), f / (f - n)) if reversed_ else (-1.0 / (f - n), -n / (f - n))
    if infinite:
        return (0.0, n) if reversed_ else (-1.0, -n)
    return (n / (f - n), n * f / (f - n)) if reversed_ else (-f / (f - n), -f * n / (f - n))


def matrices(camera):
    """(encoding, far, matrix, value_of(ndc)) for every hardware encoding tested."""
    P = camera.projection_matrix(near=NEAR, far=FAR)  # OpenGL [-1, 1]
    out = []

    def with_z(a, b):
        m = P.copy()
        m[2, 2], m[2, 3] = a, b
        return m

    win = lambda z: (z + 1.0) / 2.0
    ident = lambda z: z
    out.append(("gl_window", FAR, P, win))
    out.append(("gl_ndc", FAR, P, ident))
    Prev = P.copy()
    Prev[2] = -P[2]  # reversed OpenGL: near -> +1, far -> -1
    out.append(("gl_window_reversed", FAR, Prev, win))
    out.append(("gl_ndc_reversed", FAR, Prev, ident))
    out.append(("d3d", FAR, with_z(*_zero_to_one(NEAR, FAR, ortho=camera.ortho)), ident))
    out.append(("d3d_reversed", FAR, with_z(*_zero_to_one(NEAR, FAR, ortho=camera.ortho, reversed_=True)), ident))
    if not camera.ortho:
        out.append(("gl_window", math.inf, with_z(-1.0, -2.0 * NEAR), win))  # infinite OpenGL
        out.append(("d3d", math.inf, with_z(*_zero_to_one(NEAR, 0, infinite=True)), ident))
        out.append(("d3d_reversed", math.inf, with_z(*_zero_to_one(NEAR, 0, infinite=True, reversed_=True)), ident))
    return out


def project_depth(camera, depth, P):
    """NDC z of each pixel's eye-space point: P @ [X, Y, Z, 1], divided by w."""
    pos = camera.eye_positions(depth).reshape(-1, 3)
    clip = np.concatenate([pos, np.ones((pos.shape[0], 1))], axis=1) @ P.T
    return (clip[:, 2] / clip[:, 3]).reshape(camera.shape)


def _ndc_range(enc):
    return (0.0, 1.0) if enc.startswith("d3d") else (-1.0, 1.0)


@pytest.mark.parametrize("which", ["perspective", "orthographic"])
def test_hardware_depth_encodings(tmp_path, rng, cam, ocam, which):
    camera = cam if which == "perspective" else ocam
    d = rng.uniform(NEAR * 1.01, FAR * 0.99, camera.shape)
    d[0, :3] = [NEAR, FAR * 0.999, NEAR * 1.0001]
    for enc, far, P, value_of in matrices(camera):
        # sanity of the test's own matrices: near and far planes land on the ends of the NDC range
        lo, hi = _ndc_range(enc)
        zn, zf = (hi, lo) if enc.endswith("_reversed") else (lo, hi)
        probe = Camera(1, 1, 1.0, 1.0, 0.5, 0.5, ortho=camera.ortho)
        assert project_depth(probe, np.array([[NEAR]]), P)[0, 0] == pytest.approx(zn, abs=1e-12)
        if math.isfinite(far):
            assert project_depth(probe, np.array([[far]]), P)[0, 0] == pytest.approx(zf, abs=1e-12)
        stored = value_of(project_depth(camera, d, P))
        # float64 in memory, from near/far and from the matrix
        got = hio.depth_to_linear(stored, encoding=enc, camera=camera, near=NEAR, far=far)
        np.testing.assert_allclose(got, d, rtol=1e-9, err_msg=f"{enc} far={far}")
        got = hio.depth_to_linear(stored, encoding=enc, camera=camera, projection=P)
        np.testing.assert_allclose(got, d, rtol=1e-9, err_msg=f"{enc} far={far} (matrix)")
        # inverse converter
        np.testing.assert_allclose(
            hio.linear_to_depth(d, encoding=enc, camera=camera, near=NEAR, far=far), stored, atol=1e-12, err_msg=enc
        )
        # through a float32 EXR file: 24 bits of window depth; loss grows like eps32 * d / near
        p = tmp_path / f"{enc}.exr"
        hio.write_exr(p, {"Z": stored})
        got = hio.read_depth(p, camera=camera, encoding=enc, near=NEAR, far=far)
        np.testing.assert_allclose(got, d, rtol=2e-5, err_msg=f"{enc} far={far} (file)")
        # background: the far-plane value (1, or 0 / -1 reversed), NaN, values outside the range
        slo, shi = (-1.0, 1.0) if enc.startswith("gl_ndc") else (0.0, 1.0)  # range of stored values
        far_value = slo if enc.endswith("_reversed") else shi
        beyond = shi + 0.5 if enc.endswith("_reversed") else slo - 0.5
        bg = hio.depth_to_linear(np.array([far_value, np.nan, np.inf, beyond]), encoding=enc, camera=camera, near=NEAR, far=far)
        assert np.all(np.isposinf(bg)), (enc, bg)
        assert hio.linear_to_depth(np.array([np.inf]), encoding=enc, camera=camera, near=NEAR, far=far)[0] == far_value


def test_ray_distance(rng, cam, ocam):
    for camera in (cam, ocam):
        d = rng.uniform(1.0, 20.0, camera.shape)
        pos = camera.eye_positions(d)
        if camera.ortho:
            r = d.copy()  # orthographic: distance from the eye plane along the parallel rays
        else:
            r = np.linalg.norm(pos, axis=-1)  # distance from the eye
        r[0, 0] = 1e10
        got = hio.depth_to_linear(r, encoding="ray", camera=camera)
        assert np.isposinf(got[0, 0])
        np.testing.assert_allclose(got.ravel()[1:], d.ravel()[1:], rtol=1e-12)
        np.testing.assert_allclose(hio.linear_to_depth(d, encoding="ray", camera=camera).ravel()[1:], r.ravel()[1:], rtol=1e-12)


def test_linear_background_threshold():
    v = np.array([1.0, 1e10, 2e10, 0.0, -3.0, np.nan, -np.inf, 9.9e9])
    got = hio.depth_to_linear(v)
    np.testing.assert_array_equal(got, [1.0, np.inf, np.inf, np.inf, np.inf, np.inf, np.inf, 9.9e9])
    assert hio.depth_to_linear(np.array([2e10]), background=None)[0] == 2e10


def test_hardware_depth_parameter_errors(cam, ocam):
    v = np.full(cam.shape, 0.5)
    with pytest.raises(InputError) as e:
        hio.depth_to_linear(v, encoding="gl_window", camera=cam)
    assert_names(e, "near", "far", "projection")
    with pytest.raises(InputError) as e:
        hio.depth_to_linear(v, encoding="gl_window", near=0.1, far=10)
    assert_names(e, "camera")
    with pytest.raises(InputError) as e:
        hio.depth_to_linear(v, encoding="gl_window", camera=ocam, near=0.1, far=math.inf)
    assert_names(e, "orthographic")
    with pytest.raises(InputError) as e:
        hio.depth_to_linear(v, encoding="gl_window", camera=cam, near=1.0, far=0.5)
    assert_names(e, "far", "near")
    with pytest.raises(InputError) as e:
        hio.depth_to_linear(v, encoding="gl_window", camera=cam, near=-1.0, far=5)
    assert_names(e, "near")
    P = cam.projection_matrix(near=0.1, far=10)
    Prev = P.copy()
    Prev[2] = -P[2]
    with pytest.raises(InputError) as e:
        hio.depth_to_linear(v, encoding="gl_window", camera=cam, projection=Prev)
    assert_names(e, "reversed", "gl_window_reversed")
    with pytest.raises(InputError) as e:
        hio.depth_to_linear(v, encoding="gl_window", camera=ocam, projection=P)
    assert_names(e, "perspective", "orthographic")
    with pytest.raises(InputError) as e:
        hio.depth_to_linear(v, encoding="gl_window", camera=cam, projection=P, near=0.1, far=10)
    assert_names(e, "projection")
    with pytest.raises(InputError) as e:
        hio.depth_to_linear(v, encoding="opengl")
    assert_names(e, "opengl", "gl_window")
    with pytest.raises(InputError) as e:
        hio.depth_to_linear(np.ones((3, 3)), encoding="ray", camera=cam)
    assert_names(e, "shape")


def test_integer_depth_images(tmp_path, cam):
    d = np.linspace(NEAR * 1.1, FAR * 0.9, cam.width * cam.height).reshape(cam.shape)
    P = cam.projection_matrix(near=NEAR, far=FAR)
    win = (project_depth(cam, d, P) + 1) / 2
    p = tmp_path / "depth16.png"
    iio.imwrite(p, np.rint(win * 65535).astype(np.uint16), plugin="pillow")
    got = hio.read_depth(p, camera=cam, encoding="gl_window", near=NEAR, far=FAR)
    # 16-bit window depth is coarse far away: compare in window space instead
    back = hio.linear_to_depth(got, encoding="gl_window", camera=cam, near=NEAR, far=FAR)
    np.testing.assert_allclose(back, win, atol=1.0 / 65535)
    with pytest.raises(InputError) as e:
        hio.read_depth(p, camera=cam)  # linear depth in an integer image: units unknown
    assert_names(e, p, "linear")
    t = tmp_path / "depth.tif"
    iio.imwrite(t, d.astype(np.float32), plugin="pillow")
    np.testing.assert_allclose(hio.read_depth(t, camera=cam), d, rtol=1e-7)


# ------------------------------------------------------------------------------ normal encodings
def test_world_normals_match_eye_normals(tmp_path, rng, cam):
    d = rng.uniform(1.0, 10.0, cam.shape)
    n = facing_normals(rng, cam, d)
    R = random_rotation(rng)
    for scale in (1.0, 2.5):
        M = np.eye(4)
        M[:3, :3] = scale * R
        M[:3, 3] = rng.normal(size=3)
        n_world = n @ R.T  # R n for each normal
        got = hio.normals_to_eye(n_world, encoding="world", camera_to_world=M)
        np.testing.assert_allclose(got, n, atol=1e-12)
        np.testing.assert_allclose(hio.normals_from_eye(n, encoding="world", camera_to_world=M), n_world, atol=1e-12)
    # the same through files: world-space file + camera_to_world == eye-space file
    pw, pe = tmp_path / "world.exr", tmp_path / "eye.exr"
    hio.write_exr(pw, {f"Normal.{c}": n_world[..., i] for i, c in enumerate("XYZ")})
    hio.write_exr(pe, {f"Normal.{c}": n[..., i] for i, c in enumerate("XYZ")})
    a = hio.read_normals(pw, depth=d, camera=cam, encoding="world", camera_to_world=M)
    b = hio.read_normals(pe, depth=d, camera=cam, encoding="eye_gl")
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_dx_and_packed_normals(tmp_path, rng, cam):
    d = rng.uniform(1.0, 10.0, cam.shape)
    n = facing_normals(rng, cam, d)
    dx = n * [1.0, 1.0, -1.0]  # left-handed view space: +Z into the screen
    np.testing.assert_allclose(hio.normals_to_eye(dx, encoding="eye_dx"), n, atol=1e-12)
    np.testing.assert_allclose(hio.normals_from_eye(n, encoding="eye_dx"), dx, atol=1e-12)
    packed = (n + 1.0) / 2.0
    np.testing.assert_allclose(hio.normals_to_eye(packed, encoding="packed_eye_gl"), n, atol=1e-12)
    np.testing.assert_allclose(hio.normals_to_eye((dx + 1) / 2, encoding="packed_eye_dx"), n, atol=1e-12)
    # 8-bit PNG normal map: quantisation of 1/255 per component
    p = tmp_path / "normals.png"
    img = np.rint(packed * 255).astype(np.uint8)
    img[0, 0] = 0  # black: "no normal"
    iio.imwrite(p, img, plugin="pillow")
    got = hio.read_normals(p, depth=d, camera=cam, encoding="packed_eye_gl")
    np.testing.assert_array_equal(got[0, 0], [0.0, 0.0, 0.0])
    cosines = np.sum(got * n, axis=-1).ravel()[1:]
    assert np.all(cosines > math.cos(math.radians(1.5)))


def test_orientation_and_missing_normals(rng, cam, ocam):
    for camera in (cam, ocam):
        d = rng.uniform(1.0, 10.0, camera.shape)
        n = facing_normals(rng, camera, d)
        stored = n.copy()
        stored[::2] *= -1  # half of them face away
        stored *= 3.0  # not unit length
        stored[0, 0] = [np.nan, 0, 1]
        stored[0, 1] = [0, 0, 0]
        stored[0, 2] = [1e-9, 0, 0]
        got = hio.orient_normals(hio.normals_to_eye(stored, encoding="eye_gl"), d, camera)
        assert np.all(np.isfinite(got))
        np.testing.assert_array_equal(got[0, :3], 0.0)
        np.testing.assert_allclose(got.reshape(-1, 3)[3:], n.reshape(-1, 3)[3:], atol=1e-12)
        if camera.ortho:
            assert np.all(got[..., 2] >= 0)
        else:
            assert np.all(-np.sum(got * camera.eye_positions(d), axis=-1) >= 0)


def test_world_normals_errors(cam):
    n = np.zeros(cam.shape + (3,))
    with pytest.raises(InputError) as e:
        hio.normals_to_eye(n, encoding="world")
    assert_names(e, "camera_to_world")
    M = np.eye(4)
    M[3, :3] = [1, 2, 3]  # transposed (column-major) matrix
    with pytest.raises(InputError) as e:
        hio.normals_to_eye(n, encoding="world", camera_to_world=M)
    assert_names(e, "camera_to_world", "last row")
    with pytest.raises(InputError) as e:
        hio.normals_to_eye(n, encoding="world", camera_to_world=np.zeros((4, 4)) + np.diag([0, 0, 0, 1]))
    assert_names(e, "camera_to_world", "singular")
    with pytest.raises(InputError) as e:
        hio.normals_to_eye(n, encoding="object")
    assert_names(e, "object", "eye_gl")


# ------------------------------------------------------------------------------ bad inputs
def test_missing_empty_truncated_and_foreign_files(tmp_path, rng, cam):
    missing = tmp_path / "nope.exr"
    with pytest.raises(InputError) as e:
        hio.read_depth(missing, camera=cam)
    assert_names(e, missing, "no such file")
    empty = tmp_path / "empty.exr"
    empty.write_bytes(b"")
    with pytest.raises(InputError) as e:
        hio.read_depth(empty, camera=cam)
    assert_names(e, empty, "empty")
    text = tmp_path / "text.exr"
    text.write_text("this is not an image")
    with pytest.raises(InputError) as e:
        hio.read_exr(text)
    assert_names(e, text, "not an OpenEXR")
    good = tmp_path / "good.exr"
    hio.write_exr(good, {"Z": rng.uniform(1, 2, cam.shape)})
    data = good.read_bytes()
    for cut in (len(data) // 2, 40, len(data) - 1):
        bad = tmp_path / f"cut{cut}.exr"
        bad.write_bytes(data[:cut])
        with pytest.raises(InputError) as e:
            hio.read_depth(bad, camera=cam)
        assert_names(e, bad)
    # a multipart file cut inside its last part: the bindings silently return the first part only
    mp = tmp_path / "mp.exr"
    blender_file(mp, rng.uniform(1, 2, cam.shape), np.ones(cam.shape + (3,)))
    data = mp.read_bytes()
    bad = tmp_path / "mp_cut.exr"
    bad.write_bytes(data[: len(data) - 50])
    with pytest.raises(InputError) as e:
        hio.read_exr(bad)
    assert_names(e, bad, "truncated")
    for cut in np.linspace(1, len(data) - 1, 40).astype(int):  # no cut reads silently
        bad.write_bytes(data[:cut])
        with pytest.raises(InputError):
            hio.read_exr(bad)


def test_no_usable_channel_and_size_mismatch(tmp_path, rng, cam):
    p = tmp_path / "alpha.exr"
    hio.write_exr(p, {"A": rng.uniform(size=cam.shape), "foo": rng.uniform(size=cam.shape)})
    with pytest.raises(InputError) as e:
        hio.read_depth(p, camera=cam)
    assert_names(e, p, "none found", "A", "foo")
    with pytest.raises(InputError) as e:
        hio.read_normals(p, depth=np.ones(cam.shape), camera=cam)
    assert_names(e, p, "none found")
    small = Camera.perspective(60, W // 2, H // 2)
    d = tmp_path / "d.exr"
    hio.write_exr(d, {"Z": rng.uniform(1, 2, small.shape)})
    n = tmp_path / "n.exr"
    hio.write_exr(n, {f"N.{c}": rng.normal(size=cam.shape) for c in "XYZ"})
    depth = hio.read_depth(d, camera=small)
    with pytest.raises(InputError) as e:
        hio.read_normals(n, depth=depth, camera=small)
    assert_names(e, n, "N.X", f"{W}x{H}", f"{W // 2}x{H // 2}")
    with pytest.raises(InputError) as e:
        hio.read_depth(d, camera=cam)
    assert_names(e, d, "'Z'", "camera")
    with pytest.raises(InputError) as e:
        hio.read_depth(f"{n}:N.X", camera=cam, encoding="ray", near=1, far=2)
    assert_names(e, n, "N.X", "ray")


# ------------------------------------------------------------------------------ atomic writes
def test_bad_output_leaves_nothing(tmp_path, rng):
    dest = tmp_path / "ao.exr"
    png = tmp_path / "ao.png"
    ao = rng.uniform(size=(H, W))
    for bad in (np.where(ao > 0.5, np.nan, ao), ao[None], ao * 2, np.zeros((0, 3)), ao.astype(bool)):
        with pytest.raises(InputError) as e:
            hio.write_ao_exr(dest, bad)
        assert_names(e, dest)
        with pytest.raises(InputError) as e:
            hio.write_png(png, bad)
        assert_names(e, png)
    assert list(tmp_path.iterdir()) == []
    # existing files keep their content
    hio.write_ao_exr(dest, ao)
    hio.write_png(png, ao)
    before = dest.read_bytes(), png.read_bytes()
    with pytest.raises(InputError):
        hio.write_ao_exr(dest, np.full((H, W), np.inf))
    with pytest.raises(InputError):
        hio.write_png(png, -ao)
    assert (dest.read_bytes(), png.read_bytes()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ao.exr", "ao.png"]
    with pytest.raises(InputError) as e:
        hio.write_ao_exr(tmp_path / "no_such_dir" / "ao.exr", ao)
    assert_names(e, "no_such_dir")


def test_crash_mid_write_keeps_old_file(tmp_path, rng, monkeypatch):
    ao = rng.uniform(size=(H, W))
    dest = tmp_path / "ao.exr"
    png = tmp_path / "ao.png"
    hio.write_ao_exr(dest, ao)
    hio.write_png(png, ao)
    before = dest.read_bytes(), png.read_bytes()

    class CrashingFile:
        def __init__(self, *args, **kwargs):
            pass

        def write(self, filename):
            with open(filename, "wb") as f:
                f.write(b"v/1\x01half-written")
            raise RuntimeError("disk on fire")

    def crashing_imwrite(uri, *args, **kwargs):
        with open(uri, "wb") as f:
            f.write(b"\x89PNG partial")
        raise OSError("disk on fire")

    monkeypatch.setattr(OpenEXR, "File", CrashingFile)
    monkeypatch.setattr(iio, "imwrite", crashing_imwrite)
    with pytest.raises(InputError) as e:
        hio.write_ao_exr(dest, 1 - ao)
    assert_names(e, dest, "disk on fire")
    with pytest.raises(InputError) as e:
        hio.write_png(png, 1 - ao)
    assert_names(e, png, "disk on fire")
    with pytest.raises(InputError):
        hio.write_ao_exr(tmp_path / "new.exr", ao)
    assert (dest.read_bytes(), png.read_bytes()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ao.exr", "ao.png"]

    def interrupted(uri, *args, **kwargs):
        with open(uri, "wb") as f:
            f.write(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(iio, "imwrite", interrupted)
    with pytest.raises(KeyboardInterrupt):
        hio.write_png(png, ao)
    assert png.read_bytes() == before[1]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ao.exr", "ao.png"]


# ------------------------------------------------------------------------------ camera files
def _write_json(path, obj):
    path.write_text(json.dumps(obj) if not isinstance(obj, str) else obj)
    return path


def test_camera_file_forms(tmp_path):
    p = _write_json(tmp_path / "fovy.json", {"width": 640, "height": 480, "fovy_deg": 60})
    cf = hio.load_camera(p)
    ref = Camera.perspective(60, 640, 480)
    assert cf.camera == ref and cf.camera_to_world is None and cf.near is None and cf.projection is None
    assert cf.depth_kwargs() == {}
    P = ref.projection_matrix(near=0.1, far=100.0)
    M = np.eye(4)
    M[:3, 3] = [1, 2, 3]
    p = _write_json(
        tmp_path / "proj.json",
        {"width": 640, "height": 480, "projection": P.tolist(), "near": 0.1, "far": 100.0, "camera_to_world": M.tolist()},
    )
    cf = hio.load_camera(p)
    assert np.allclose([cf.camera.fx, cf.camera.fy, cf.camera.cx, cf.camera.cy], [ref.fx, ref.fy, ref.cx, ref.cy])
    np.testing.assert_array_equal(cf.projection, P)
    np.testing.assert_array_equal(cf.camera_to_world, M)
    assert cf.depth_kwargs() == {"near": 0.1, "far": 100.0}
    p = _write_json(tmp_path / "ortho.json", {"width": 64, "height": 32, "ortho_height": 2.0, "near": 1, "far": 5})
    cf = hio.load_camera(p)
    assert cf.camera == Camera.orthographic(2.0, 64, 32) and cf.camera.ortho
    p = _write_json(tmp_path / "inf.json", {"width": 64, "height": 32, "fovy_deg": 45, "near": 0.1, "far": "inf"})
    assert hio.load_camera(p).far == math.inf
    p = _write_json(tmp_path / "intr.json", {"width": 64, "height": 32, "fx": 50, "fy": 50, "cx": 32.5, "cy": 16})
    assert hio.load_camera(p).camera == Camera.from_intrinsics(50, 50, 32.5, 16, 64, 32)
    # redundant descriptions that agree (the bundled scenes: fovy_deg + Blender's float32 projection)
    P32 = ref.projection_matrix(near=0.05, far=100.0).astype(np.float32).astype(np.float64)
    p = _write_json(
        tmp_path / "both.json",
        {"width": 640, "height": 480, "fovy_deg": 60, "projection": P32.tolist(), "near": 0.05, "far": 100.0},
    )
    cf = hio.load_camera(p)
    assert cf.camera == ref  # built from fovy_deg, the exact description
    np.testing.assert_array_equal(cf.projection, P32)
    # Camera.to_json output is a valid camera file
    p = _write_json(tmp_path / "tojson.json", ref.to_json())
    assert hio.load_camera(p).camera == ref


def test_camera_file_roundtrip(tmp_path, cam, ocam):
    M = np.eye(4)
    M[:3, :3] = random_rotation(np.random.default_rng(5))
    for camera, kw in (
        (cam, {}),
        (ocam, {"near": 0.5, "far": 9.0}),
        (cam, {"near": 0.1, "far": math.inf, "camera_to_world": M}),
        (cam, {"projection": cam.projection_matrix(near=0.2, far=20.0), "near": 0.2, "far": 20.0}),
    ):
        p = tmp_path / "cam.json"
        hio.save_camera(p, camera, **kw)
        cf = hio.load_camera(p)
        assert cf.camera.ortho == camera.ortho
        np.testing.assert_allclose(
            [cf.camera.fx, cf.camera.fy, cf.camera.cx, cf.camera.cy], [camera.fx, camera.fy, camera.cx, camera.cy], rtol=1e-12
        )
        assert cf.near == kw.get("near") and cf.far == kw.get("far")
        q = tmp_path / "cam2.json"
        hio.save_camera(q, cf)
        assert json.loads(q.read_text()) == json.loads(p.read_text())
    assert no_temp_files(tmp_path) == []


@pytest.mark.parametrize(
    "content, words",
    [
        ({"height": 480, "fovy_deg": 60}, ["'width'", "missing"]),
        ({"width": 640, "height": 480}, ["missing", "fovy_deg", "projection"]),
        ({"width": -640, "height": 480, "fovy_deg": 60}, ["'width'"]),
        ({"width": 640.5, "height": 480, "fovy_deg": 60}, ["'width'"]),
        ({"width": True, "height": 480, "fovy_deg": 60}, ["'width'"]),
        ({"width": 640, "height": 0, "fovy_deg": 60}, ["'height'"]),
        ({"width": 640, "height": 480, "fovy_deg": 0}, ["'fovy_deg'", "(0, 180)"]),
        ({"width": 640, "height": 480, "fovy_deg": 180}, ["'fovy_deg'", "(0, 180)"]),
        ({"width": 640, "height": 480, "fovy_deg": "wide"}, ["'fovy_deg'"]),
        ({"width": 640, "height": 480, "fov_deg": 60}, ["unknown", "'fov_deg'"]),
        ({"width": 640, "height": 480, "fovy_deg": 60, "projection": np.eye(4).tolist()}, ["different cameras"]),
        (
            {"width": 640, "height": 480, "fovy_deg": 50,
             "projection": Camera.perspective(60, 640, 480).projection_matrix(near=0.1, far=100).tolist()},
            ["'fovy_deg'", "'projection'", "different cameras"],
        ),
        ({"width": 640, "height": 480, "projection": [[1, 0], [0, 1]]}, ["projection", "4x4"]),
        ({"width": 640, "height": 480, "projection": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 0]]}, ["projection", "last row"]),
        ({"width": 640, "height": 480, "fovy_deg": 60, "near": 0.1}, ["'near'", "'far'"]),
        ({"width": 640, "height": 480, "fovy_deg": 60, "near": 1, "far": 0.5}, ["'far'"]),
        ({"width": 640, "height": 480, "fovy_deg": 60, "near": -1, "far": 5}, ["'near'"]),
        ({"width": 64, "height": 48, "ortho_height": 2, "near": 1, "far": "inf"}, ["orthographic"]),
        ({"width": 64, "height": 48, "ortho_height": -2}, ["ortho_height"]),
        ({"width": 64, "height": 48, "fovy_deg": 60, "ortho": True}, ["'ortho'"]),
        ({"width": 64, "height": 48, "fx": 10, "fy": 10, "cx": 3}, ["'cy'", "missing"]),
        ({"width": 64, "height": 48, "fovy_deg": 60, "camera_to_world": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [1, 2, 3, 1]]},
         ["camera_to_world", "last row"]),
        (
            {"width": 640, "height": 480, "projection": Camera.perspective(60, 640, 480).projection_matrix(near=0.1, far=100).tolist(),
             "near": 0.1, "far": 200},
            ["disagree"],
        ),
        ("{\"width\": 640, ", ["malformed JSON", "line 1"]),
        ("[1, 2, 3]", ["JSON object"]),
        ("   ", ["empty"]),
        ('{"width": 640, "height": 480, "fovy_deg": NaN}', ["'fovy_deg'", "finite"]),
        # the checks of hbao_ref._validate (issue 17), wrapped into InputError naming the file and the key
        ({"width": 6.5, "height": 48, "fovy_deg": 60}, ["'width'", "integer", "6.5"]),
        ({"width": 64, "height": True, "fovy_deg": 60}, ["'height'", "integer", "True"]),
        ({"width": 64, "height": 0, "fovy_deg": 60}, ["'height'", ">= 1"]),
        ({"width": 64, "height": 48, "fovy_deg": "60"}, ["'fovy_deg'", "must be a number"]),
        ('{"width": 64, "height": 48, "fovy_deg": 60, "near": 1, "far": -Infinity}', ["'far'", "+inf"]),
        ('{"width": 64, "height": 48, "fovy_deg": 1e400}', ["'fovy_deg'", "finite"]),
    ],
)
def test_camera_file_errors(tmp_path, content, words):
    p = _write_json(tmp_path / "camera.json", content)
    with pytest.raises(InputError) as e:
        hio.load_camera(p)
    assert_names(e, p, *words)


def test_camera_file_missing_and_save_errors(tmp_path, cam):
    with pytest.raises(InputError) as e:
        hio.load_camera(tmp_path / "none.json")
    assert_names(e, "none.json", "no such file")
    dest = tmp_path / "cam.json"
    with pytest.raises(InputError):
        hio.save_camera(dest, cam, near=0.1)  # far missing
    with pytest.raises(InputError):
        hio.save_camera(dest, cam, camera_to_world=np.zeros((4, 4)))
    with pytest.raises(InputError):
        hio.save_camera(dest, cam, projection=Camera.perspective(30, W, H).projection_matrix())
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("fn", [hio.normals_to_eye, hio.normals_from_eye])
@pytest.mark.parametrize("bad, words", [
    (np.zeros((2, 2, 3), complex), ["normals", "real numeric", "complex"]),
    (np.array([["a", "b", "c"]]), ["normals", "real numeric"]),
    ([[0, 0, 1], [0, 1]], ["normals", "real numeric"]),
    (np.zeros((2, 2, 2)), ["normals", "(..., 3)", "(2, 2, 2)"]),
])
def test_normal_encodings_check_their_input(fn, bad, words):
    # io's one check of stored normals, for both directions (it was two copies; the decoding one
    # turned strings into numbers and the encoding one let NumPy's own errors through).
    with pytest.raises(InputError) as e:
        fn(bad)
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_input_error_is_value_error():
    assert issubclass(InputError, ValueError)


def test_docs_camera_example_loads(tmp_path):
    import re

    doc = (Path(__file__).resolve().parents[1] / "docs" / "io.md").read_text()
    example = re.search(r"```json\n(.*?)```", doc, re.S).group(1)
    cf = hio.load_camera(_write_json(tmp_path / "example.json", example))
    assert cf.camera.width == 640 and cf.near == 0.1 and cf.camera_to_world is not None


def test_positional_encodings_are_deprecated_and_still_work():
    # issue 17: io's ``encoding`` is keyword-only; the 0.1 positional form warns and gives the same values.
    cam = Camera.perspective(60, 4, 3)
    d = np.linspace(0.5, 5.0, 12).reshape(3, 4)
    stored = hio.linear_to_depth(d, encoding="gl_window", camera=cam, near=0.1, far=10.0)
    with pytest.warns(DeprecationWarning, match="encoding"):
        old = hio.depth_to_linear(stored, "gl_window", camera=cam, near=0.1, far=10.0)
    np.testing.assert_allclose(old, d, rtol=1e-9)
    n = np.array([[0.0, 0.6, 0.8]])
    with pytest.warns(DeprecationWarning, match="encoding"):
        dx = hio.normals_from_eye(n, "eye_dx")
    np.testing.assert_array_equal(dx, [[0.0, 0.6, -0.8]])
    with pytest.raises(TypeError, match="multiple values"):
        hio.normals_to_eye(n, "eye_dx", encoding="eye_gl")


def test_arrays_given_to_io_are_checked_in_one_place(tmp_path):
    # io._files.real_array: the writers, load_image (compare's arrays) and the normal encodings refuse the same
    # non-numeric arrays with the same words, naming what they got; nothing is written.
    for call, words in ((lambda: hio.write_ao_exr(tmp_path / "ao.exr", np.zeros((2, 2), complex)), ["ao", "complex"]),
                        (lambda: hio.write_png(tmp_path / "ao.png", np.array([["a"]])), ["image", "<U1"]),
                        (lambda: hio.load_image(np.zeros((2, 2), complex), what="mask"), ["mask", "complex"]),
                        (lambda: hio.normals_to_eye(np.zeros((1, 3), complex)), ["normals", "complex"])):
        with pytest.raises(InputError) as e:
            call()
        assert_names(e, "must be a real numeric array", *words)
    assert list(tmp_path.iterdir()) == []
