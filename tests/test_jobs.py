"""The job of ``hbao-ref ao`` (hbao_ref.jobs.AOJob): every field survives its JSON, and ``ao`` is argv -> job.

Truths: the fields of the classes themselves (dataclasses.fields), set to values other than their defaults;
the bytes ``hbao-ref ao`` writes, against run_ao_job on the job built by hand.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

from hbao_ref import BlurParams, HBAOParams
from hbao_ref.jobs import AOJob, run_ao_job

DATA = Path(__file__).resolve().parent.parent / "data"


def _other(field, value):
    """A value of ``field``'s kind other than ``value`` (None-valued fields get one of their kind)."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return value + 1
    if isinstance(value, float):
        return 0.5 if math.isinf(value) else value * 1.5 if value else 1.0
    if isinstance(value, str):
        return value + "x"
    return {"fovy": 40.0, "ortho_height": 2.0, "near": 0.1, "far": math.inf, "normals": "n.exr", "png": "a.png",
            "dump_stages": "st", "camera": "c.json", "normal_encoding": "world"}.get(field)


def test_every_field_survives_json():
    """Each field of the job, of HBAOParams and of BlurParams, at a non-default value, comes back equal."""
    base = AOJob(depth="d.exr", output="o.exr", fovy=30.0)
    cases = 0
    for f in dataclasses.fields(AOJob):
        if f.name in ("params", "blur"):
            continue
        v = _other(f.name, getattr(base, f.name))
        assert v is not None, f"AOJob.{f.name}: give a value in _other"
        changes = {f.name: v}
        if f.name in ("camera", "ortho_height"):
            changes["fovy"] = None
        if f.name in ("depth_encoding", "resolution", "dtype"):
            changes[f.name] = {"depth_encoding": "ray", "resolution": "half", "dtype": "float32"}[f.name]
        job = base.replace(**changes)
        assert AOJob.from_json(job.to_json()) == job, f.name
        assert job.to_json() != base.to_json(), f.name
        cases += 1
    from hbao_ref.params import NDOTV_FIELDS

    chosen = {"sigma_spatial": 0.7, "max_radius_px": 4.0, "sky_depth": 3.0, "background_depth": 2.0,
              "ndotv_bias": 0.2, "march_radius_scale": 0.5, "small_scale_ao": 1.0, "range_profile_near": 0.5}
    for cls, name in [(HBAOParams, "params"), (BlurParams, "blur")]:
        for f in dataclasses.fields(cls):
            d = getattr(cls(), f.name)
            v = chosen.get(f.name)
            choices = _choices(f.name)
            if v is None:
                v = _other(f.name, d) if choices is None else next(c for c in choices if c != d)
            # the N.V estimator's fields act only with it (large_scale_ao beside small_scale_ao)
            ctx = {"estimator": "ndotv"} if f.name in NDOTV_FIELDS else {}
            if f.name == "large_scale_ao":
                ctx["small_scale_ao"] = 1.0
            job = base.replace(**{name: cls(**{**ctx, f.name: v})})
            back = AOJob.from_json(job.to_json())
            assert back == job and getattr(getattr(back, name), f.name) == v, f"{cls.__name__}.{f.name}"
            assert json.loads(job.to_json())[name] == json.loads(getattr(job, name).to_json())
            cases += 1
    assert cases == len(dataclasses.fields(AOJob)) - 2 + len(dataclasses.fields(HBAOParams)) + len(
        dataclasses.fields(BlurParams))
    assert AOJob.from_json(base.replace(blur=None).to_json()).blur is None


def _choices(name):
    """The choices of the command-line option that stores into field ``name`` (None: no choices)."""
    import argparse

    from hbao_ref.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return next((a.choices for a in sub.choices["ao"]._actions if a.dest == name), None)


def test_bad_jobs_are_refused_naming_the_field():
    with pytest.raises(ValueError, match="exactly one of camera, fovy, ortho_height"):
        AOJob(depth="d.exr", output="o.exr")
    with pytest.raises(ValueError, match="params must be an HBAOParams"):
        AOJob(depth="d.exr", output="o.exr", fovy=40.0, params={"radius": 1})
    with pytest.raises(ValueError, match="resolution"):
        AOJob(depth="d.exr", output="o.exr", fovy=40.0, resolution="quarter")
    with pytest.raises(ValueError, match="unknown field"):
        AOJob.from_dict({"depth": "d.exr", "output": "o.exr", "fovy": 40.0, "radius": 1.0})


def test_ao_is_its_job(tmp_path):
    """`hbao-ref ao` with options writes the bytes of run_ao_job on the job written out by hand."""
    from hbao_ref.cli import main

    d = DATA / "blender"
    a, b = tmp_path / "a.exr", tmp_path / "b.exr"
    assert main(["ao", "--depth", str(d / "render.exr"), "--camera", str(d / "camera.json"), "--radius", "0.3",
                 "--contrast", "1.5", "--normal-power", "2", "--exact-blur", "--float32", "-o", str(a),
                 "--png", str(tmp_path / "a.png"), "--quiet"]) == 0
    job = AOJob(depth=str(d / "render.exr"), camera=str(d / "camera.json"), output=str(b),
                png=str(tmp_path / "b.png"), params=HBAOParams(radius=0.3, contrast=1.5),
                blur=BlurParams(normal_power=2.0, separable=False), dtype="float32")
    res = run_ao_job(job)
    assert a.read_bytes() == b.read_bytes()
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()
    assert res.outputs == (str(b), str(tmp_path / "b.png")) and res.ao.shape == res.camera.shape
