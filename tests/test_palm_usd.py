"""The palm and the creases through USD and the CLI: stored, read back, painted, baked."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, assert_valid_usd
from pxr import Usd, UsdGeom

from usdhand.cli import main
from usdhand.deformers.stack import deform
from usdhand.rig.creases import crease_profile, polyline_distance
from usdhand.rig.model import DEFAULT_STACK
from usdhand.usd.rig_check import read_rig
from usdhand.usd.rigio import find_rigged_mesh

SAMPLE_CREASES = ROOT / "samples" / "creases.json"


@pytest.fixture(scope="module")
def rigged(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("palm")
    assert main(["sample", "-o", str(out / "hand.usda"), "--vertices", "3000"]) == 0
    assert main(["rig", str(out / "hand.usda"), "-o", str(out / "rigged.usda")]) == 0
    return out / "rigged.usda"


def _rig(path: Path):
    stage = Usd.Stage.Open(str(path))
    return read_rig(find_rigged_mesh(stage))


def test_palm_and_creases_round_trip_through_usd(rigged, sample_rig):
    stage = Usd.Stage.Open(str(rigged))
    assert_valid_usd(stage)
    rig = read_rig(find_rigged_mesh(stage))
    assert rig.deformers == list(DEFAULT_STACK)
    assert rig.schema_version == 2
    palm, creases = rig.palm, rig.creases
    assert palm.grid_shape == (5, 6) and len(palm.changeable) == 10
    assert [c.name for c in creases.curves] == ["thenar", "proximalTransverse",
                                                "distalTransverse"]
    assert creases.source == "default"
    # float32 storage keeps the rest pose exact to the project's tolerance
    rest = deform(rig, {})[0]
    assert np.abs(rest - rig.rest_points).max() <= 1e-5 * rig.frame.length
    mesh = find_rigged_mesh(stage)
    for name in ("hand:palmBlend", "hand:creaseDepth"):
        pv = UsdGeom.PrimvarsAPI(mesh).GetPrimvar(name)
        assert pv.GetInterpolation() == UsdGeom.Tokens.vertex
        assert len(pv.Get()) == rig.n_points


def test_rig_reads_a_crease_file(tmp_path, rigged):
    creases = {"creases": [{"name": "only", "points": [[0.2, 0.5], [0.8, 0.5]],
                            "width": 0.08, "depth_mm": 3.0}]}
    (tmp_path / "c.json").write_text(json.dumps(creases))
    src = rigged.parent / "hand.usda"
    assert main(["rig", str(src), "-o", str(tmp_path / "r.usda"),
                 "--creases", str(tmp_path / "c.json")]) == 0
    rig = _rig(tmp_path / "r.usda")
    (c,) = rig.creases.curves
    assert c.name == "only" and c.depth == pytest.approx(0.3)  # 3 mm in cm
    assert np.all(rig.creases.vertex_depth <= 0.3 + 1e-6)
    on = np.abs(rig.palm.uv[:, 1] - 0.5) < 0.01
    assert rig.creases.vertex_depth[on & (rig.palm.blend == 1)].max() > 0.25
    assert main(["rig", str(src), "-o", str(tmp_path / "n.usda"), "--no-creases"]) == 0
    assert _rig(tmp_path / "n.usda").deformers == [s for s in DEFAULT_STACK if s != "crease"]


@pytest.mark.parametrize("content, message", [
    ("{not json", "not valid JSON"),
    ('{"creases": []}', "non-empty"),
    ('{"creases": [{"points": [[0.1, 2.0]], "width": 0.1, "depth_mm": 1}]}', "inside [0, 1]"),
    ('{"creases": [{"points": [[0.1, 0.2]], "width": -1, "depth_mm": 1}]}', "width"),
])
def test_bad_crease_file_is_one_line_and_exit_2(tmp_path, rigged, capsys, content, message):
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    out = tmp_path / "r.usda"
    assert main(["rig", str(rigged.parent / "hand.usda"), "-o", str(out),
                 "--creases", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and message in err[0]
    assert not out.exists()


def test_painted_template_gives_the_json_creases(tmp_path, rigged):
    """Paint a polyline's stroke into the template in white and read it back as a mask: the
    crease vertices are those of the same polyline given as JSON (vertices within two pixels
    of the stroke's edge are ambiguous and not compared)."""
    import OpenImageIO as oiio

    size = 1024
    template = tmp_path / "template.png"
    assert main(["creases", str(rigged), "--template", str(template), "--size", str(size)]) == 0
    buf = oiio.ImageBuf(str(template))
    px = np.array(buf.get_pixels(oiio.FLOAT)).reshape(size, size, 3)
    assert px.max() > 0.5  # the template draws something
    crease = {"name": "painted", "points": [[0.15, 0.35], [0.5, 0.55], [0.85, 0.6]],
              "width": 0.06, "depth_mm": 1.5}
    centres = (np.arange(size) + 0.5) / size
    uu, vv = np.meshgrid(centres, 1.0 - centres)
    from usdhand.rig.creases import Crease

    curve = Crease("painted", np.array(crease["points"]), crease["width"], 1.0)
    stroke = crease_profile(np.stack([uu.ravel(), vv.ravel()], axis=1), curve) > 0
    px[stroke.reshape(size, size)] = 1.0
    painted = tmp_path / "painted.png"
    out = oiio.ImageOutput.create(str(painted))
    assert out.open(str(painted), oiio.ImageSpec(size, size, 3, oiio.UINT8))
    assert out.write_image(px.astype(np.float32))
    out.close()
    (tmp_path / "c.json").write_text(json.dumps({"creases": [crease]}))
    src = str(rigged.parent / "hand.usda")
    assert main(["rig", src, "-o", str(tmp_path / "mask.usda"), "--creases", str(painted)]) == 0
    assert main(["rig", src, "-o", str(tmp_path / "json.usda"),
                 "--creases", str(tmp_path / "c.json")]) == 0
    from_mask, from_json = _rig(tmp_path / "mask.usda"), _rig(tmp_path / "json.usda")
    uv = from_json.palm.uv
    clear = np.abs(polyline_distance(uv, curve.points) - curve.width) > 2.0 / size
    a = from_mask.creases.vertex_depth > 0
    b = from_json.creases.vertex_depth > 0
    assert b[clear].sum() >= 20
    assert np.array_equal(a[clear], b[clear])


def test_template_refuses_to_overwrite_its_input(rigged, capsys):
    assert main(["creases", str(rigged), "--template", str(rigged)]) == 2
    assert "usdhand creases: error:" in capsys.readouterr().err


def test_bake_runs_the_palm_and_crease_stages(tmp_path, rigged):
    anim, baked = tmp_path / "fist.usda", tmp_path / "fist.usdc"
    assert main(["animate", str(rigged), "--preset", "fist", "-o", str(anim),
                 "--frames", "1:4"]) == 0
    assert main(["bake", str(anim), "-o", str(baked), "--deformers", "sweep,palm,crease"]) == 0
    assert main(["bake", str(anim), "-o", str(tmp_path / "sweep.usdc"),
                 "--deformers", "sweep"]) == 0
    stage = Usd.Stage.Open(str(baked))
    mesh = UsdGeom.Mesh(find_rigged_mesh(stage))
    other = Usd.Stage.Open(str(tmp_path / "sweep.usdc"))
    sweep_only = UsdGeom.Mesh(find_rigged_mesh(other))
    rig = read_rig(mesh.GetPrim())
    full = np.array(mesh.GetPointsAttr().Get(4))
    alone = np.array(sweep_only.GetPointsAttr().Get(4))
    moved = np.linalg.norm(full - alone, axis=1)
    off_palm = np.setdiff1d(np.arange(rig.n_points), rig.palm.vertices)
    assert moved[rig.palm.vertices].max() > 0.01 * rig.frame.palm_width
    assert moved[off_palm].max() == 0.0
