"""Cases the fuzz run (tests/test_fuzz.py, profile ``fuzz``) found, fixed as explicit tests.

1. A rig whose ``hand:binding:t`` is scaled to 0 (no vertex near any fold joint) passed
   validation; ``deform`` then raised an internal ValueError from the fold stages. It is
   refused by validation now (rule ``foldJointsBound``), naming the file, prim and attribute.
2. A byte-damaged .usdc made ``usdhand bake`` run for seconds and exit 130 ("interrupted")
   with no interrupt sent: a corrupted count in the crate's sections made usd-core's reader
   loop or allocate gigabytes. Each section's count is corrupted here at the bytes that did
   so (located through the crate's table of contents, so the cases do not depend on the
   file's layout): the probe child refuses the file (time and memory bounded), exit 2 and
   one line naming it, or the file still bakes to finite points.
3. A spline parameter set to a denormal step (``hand:palm:bulgeSamples`` 2.2e-311 above the
   previous sample) passed the "increases strictly" check and deformed to NaN points; steps
   must be at least 1e-9 of the span now.
"""
from __future__ import annotations

import contextlib
import io
import struct
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, Vt

import usdhand
from usdhand.cli import main
from usdhand.rig.rig_rules import InvalidRigError
from usdhand.usd.rig_check import read_rig

MESH = "/Hand/SampleHand"


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("fuzzreg")
    usdhand.write_sample(usdhand.make_sample_hand(1500, "right"), str(d / "hand.usda"))
    usdhand.rig_file(str(d / "hand.usda"), str(d / "rigged.usda"))
    usdhand.animate_file(str(d / "rigged.usda"), "fist", str(d / "anim.usda"), frames="1:4")
    Usd.Stage.Open(str(d / "anim.usda")).Export(str(d / "flat.usdc"))
    return {"dir": d, "anim": d / "anim.usda", "usdc": d / "flat.usdc"}


def _cli(args: list[str]) -> tuple[int, list[str]]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(args)
    return rc, [ln for ln in err.getvalue().splitlines()
                if not ln.startswith("usdhand: warning")]


def test_bindings_scaled_to_zero_are_refused_before_any_work(files):
    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.subLayerPaths.append(str(files["anim"]))
    stage = Usd.Stage.Open(layer)
    attr = stage.GetPrimAtPath(MESH).GetAttribute("hand:binding:t")
    attr.Set(Vt.FloatArray.FromNumpy(np.zeros(len(attr.Get()), np.float32)))
    with pytest.raises(InvalidRigError) as err:
        read_rig(stage.GetPrimAtPath(MESH))
    assert f"{MESH}.hand:binding:t: no vertex is bound near 14 of the 14 fold joints" \
        in str(err.value)
    src = files["dir"] / "zero_t.usda"
    layer.Export(str(src))
    out = files["dir"] / "zero_t_baked.usdc"
    rc, lines = _cli(["bake", str(src), "-o", str(out)])
    assert rc == 2 and len(lines) == 1, lines
    assert str(src) in lines[0] and f"{MESH}.hand:binding:t" in lines[0], lines[0]
    assert "no vertex is bound near" in lines[0] and not out.exists()
    assert _cli(["info", str(src)])[0] == 1


def _sections(raw: bytes) -> dict[str, int]:
    """Start offset of each section of a crate file, from its table of contents."""
    toc = struct.unpack_from("<q", raw, 16)[0]
    count = struct.unpack_from("<Q", raw, toc)[0]
    out = {}
    for i in range(count):
        name, start, _ = struct.unpack_from("<16sqq", raw, toc + 8 + 32 * i)
        out[name.rstrip(b"\0").decode()] = start
    return out


COUNT_DAMAGE = [(s, k) for s in ("TOKENS", "STRINGS", "FIELDS", "FIELDSETS", "PATHS",
                                 "SPECS") for k in (2, 3, 7)]
"""(section, byte of its leading 64-bit count whose top bit is flipped): byte 2 makes the count
~8 million more (the SPECS case made the reader loop for minutes), byte 3 ~2 billion (usd-core
allocated gigabytes), byte 7 ~2^63."""


@pytest.mark.parametrize("section,byte", COUNT_DAMAGE)
def test_a_corrupted_crate_count_is_refused_in_one_line(files, section, byte):
    raw = bytearray(files["usdc"].read_bytes())
    raw[_sections(bytes(raw))[section] + byte] ^= 0x80
    src = files["dir"] / f"count_{section}_{byte}.usdc"
    src.write_bytes(bytes(raw))
    out = files["dir"] / f"count_{section}_{byte}_baked.usdc"
    rc, lines = _cli(["bake", str(src), "-o", str(out), "--frames", "1:2"])
    if rc == 0:  # the damage missed everything the bake reads
        stage = Usd.Stage.Open(str(out))  # (the damage may have renamed the prims)
        mesh = UsdGeom.Mesh(next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)))
        for t in (1, 2):
            assert np.all(np.isfinite(np.array(mesh.GetPointsAttr().Get(t))))
        return
    assert rc == 2 and len(lines) == 1, lines
    assert lines[0].startswith(f"usdhand bake: error: {src}: "), lines[0]
    assert not out.exists()


def test_the_looping_specs_count_is_refused_by_the_probe(files):
    """The case that looped: never opened in this process, refused by the probe."""
    raw = bytearray(files["usdc"].read_bytes())
    raw[_sections(bytes(raw))["SPECS"] + 2] ^= 0x80
    src = files["dir"] / "specs_loop.usdc"
    src.write_bytes(bytes(raw))
    rc, lines = _cli(["info", str(src)])
    assert rc == 2 and len(lines) == 1, lines
    assert lines[0].startswith(f"usdhand info: error: {src}: ")
    assert Sdf.Layer.Find(str(src)) is None


@pytest.mark.parametrize("attr,index", [("hand:palm:bulgeSamples", 1),
                                        ("hand:palm:uParams", 1)])
def test_a_denormal_spline_step_is_refused(files, attr, index):
    """3. ``hand:palm:bulgeSamples`` with a sample set to 2.2e-311 (so the first step is
    positive but 1e-311 small) passed validation and deformed to NaN points."""
    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.subLayerPaths.append(str(files["anim"]))
    stage = Usd.Stage.Open(layer)
    a = stage.GetPrimAtPath(MESH).GetAttribute(attr)
    values = np.array(a.Get(), dtype=np.float64)
    values[index] = values[index - 1] + 2.225073858507e-311
    a.Set(Vt.DoubleArray.FromNumpy(values))
    with pytest.raises(InvalidRigError, match=rf"{MESH}\.{attr}: must "):
        read_rig(stage.GetPrimAtPath(MESH))
