"""Rendering: golden images, the render and compare verbs, framing, and the demo's images."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest
import regen_goldens
from conftest import finger_vertex_mask

from usdhand.cli import main
from usdhand.deformers.stack import deform
from usdhand.io.images import read_image, write_image
from usdhand.render.compare import Thresholds, compare_arrays, compare_images
from usdhand.render.job import coverage_of
from usdhand.render.scene import Framing, up_vector
from usdhand.rig.skeleton import DOF_NAMES

GOLDEN = regen_goldens.GOLDEN
GOLDEN_THRESHOLDS = regen_goldens.thresholds()
CASES = ["rest", "fist", "grasp", *(f"turntable.{i:03d}" for i in range(4)), "fist_weights",
         "fist_palm", "fist_guides"]


def pixels(path: Path) -> np.ndarray:
    buf = read_image(path)
    s = buf.spec()
    return np.asarray(buf.get_pixels(oiio.UINT8)).reshape(s.height, s.width, s.nchannels)


def saturation(img: np.ndarray) -> float:
    """Mean max - min channel: 0 for greys, large for the sweep colours."""
    return float((img.max(axis=-1) - img.min(axis=-1)).mean())


@pytest.fixture(scope="module")
def rendered(sample_asset, sample_rig) -> dict[str, np.ndarray]:
    return regen_goldens.render_cases(sample_asset, sample_rig)


def _recorded_renderer() -> str:
    text = (GOLDEN / "VERSIONS.txt").read_text()
    return f"goldens from:\n{text}now:\n{regen_goldens.versions_text()}"


@pytest.mark.parametrize("case", CASES)
def test_render_matches_golden(case, rendered, tmp_path):
    out = write_image(tmp_path / f"{case}.png", rendered[case])
    result = compare_images(out, GOLDEN / f"{case}.png", GOLDEN_THRESHOLDS)
    assert result.passed, result.report() + "\n" + _recorded_renderer()


def test_golden_versions_file_names_the_renderer():
    text = (GOLDEN / "VERSIONS.txt").read_text()
    for key in ("renderer:", "gl_version:", "pyrender:", "PyOpenGL:", "OpenImageIO:"):
        assert key in text
    assert "Mesa" in text


def test_goldens_are_distinct_poses():
    imgs = {c: pixels(GOLDEN / f"{c}.png") for c in ("rest", "fist", "grasp")}
    assert not compare_arrays(imgs["rest"], imgs["fist"]).passed
    assert not compare_arrays(imgs["fist"], imgs["grasp"]).passed


def _fist_with(rig, asset, angles=None):
    from usdhand.geometry.mesh import triangulate, weld
    from usdhand.render.scene import HandRenderer

    a = regen_goldens.pose("fist") if angles is None else angles
    pts = deform(rig, a)[0]
    with HandRenderer(triangulate(asset.face_counts, asset.face_indices), regen_goldens.SIZE,
                      weld(rig.rest_points)[0]) as r:
        r.set_hand(pts)
        img, _ = r.render(Framing.of(pts, asset.up_axis))
    return img


def test_a_perturbed_binding_fails_the_comparison(sample_asset, sample_rig):
    """Shift the index finger's bound angle theta by 0.15 rad: the fist golden must fail."""
    k = sample_rig.sweep_names.index("index")
    tdh = sample_rig.bind_tdh.copy()
    tdh[finger_vertex_mask(sample_rig, "index"), k, 0] += 0.15
    broken = dataclasses.replace(sample_rig, bind_tdh=tdh)
    result = compare_arrays(_fist_with(broken, sample_asset), pixels(GOLDEN / "fist.png"),
                            GOLDEN_THRESHOLDS)
    assert result.status == "FAIL", result.report()


def test_perturbed_angles_fail_the_comparison(sample_asset, sample_rig):
    """Open the index PIP by 8 degrees: the fist golden must fail."""
    angles = regen_goldens.pose("fist").copy()
    angles[0, DOF_NAMES.index("index_pip_flex")] -= 8.0
    result = compare_arrays(_fist_with(sample_rig, sample_asset, angles),
                            pixels(GOLDEN / "fist.png"), GOLDEN_THRESHOLDS)
    assert result.status == "FAIL", result.report()


def test_camera_honours_the_up_axis():
    pts = np.random.default_rng(0).normal(size=(100, 3))
    for axis in ("Y", "Z"):
        framing = Framing.of(pts, axis)
        pose = framing.camera_pose(1.0)
        up = up_vector(axis)
        assert pose[:3, 1] @ up > 0.9  # image up is the stage's up axis
        look = -pose[:3, 2]
        to_center = framing.center - pose[:3, 3]
        assert look @ to_center / np.linalg.norm(to_center) > 0.9999
        # every point of the sphere is in front of the camera and inside the far plane
        near, far = framing.clip(pose)
        depth = (pts - pose[:3, 3]) @ look
        assert np.all(depth > near) and np.all(depth < far)


def test_z_up_hand_renders_like_the_y_up_hand(sample_asset, sample_rig):
    """The same hand rotated to a Z-up stage renders identically: the camera follows up."""
    from usdhand.geometry.mesh import triangulate, weld
    from usdhand.render.scene import HandRenderer

    y_up = sample_rig.rest_points
    z_up = np.stack([y_up[:, 0], -y_up[:, 2], y_up[:, 1]], axis=1)
    tris = triangulate(sample_asset.face_counts, sample_asset.face_indices)
    images = []
    for pts, axis in ((y_up, "Y"), (z_up, "Z")):
        with HandRenderer(tris, (128, 128), weld(y_up)[0]) as r:
            r.set_hand(pts)
            images.append(r.render(Framing.of(pts, axis))[0])
    assert compare_arrays(images[0], images[1], Thresholds(fail=0.02, failpercent=0.5)).passed


# --- usdhand render ------------------------------------------------------------------------


def test_render_frames_size_and_sheet(demo_dir, tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["render", str(demo_dir / "hand_fist_baked.usdc"), "-o", str(out),
                 "--frames", "10:12", "--size", "96x64", "--sheet"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["frame.0010.png", "frame.0011.png", "frame.0012.png", "sheet.png"]
    img = pixels(out / "frame.0010.png")
    assert img.shape == (64, 96, 3)
    assert 0.05 < coverage_of(img) < 0.7
    sheet = pixels(out / "sheet.png")
    assert sheet.shape[1] == 2 * 96 and sheet.shape[0] > 2 * 64  # 2 x 2 grid with labels
    assert "wrote 3 images" in capsys.readouterr().out


def test_posed_and_baked_inputs_render_alike(demo_dir, tmp_path):
    """`render` deforms a posed layer itself: same pixels as the baked points."""
    for name in ("hand_fist.usda", "hand_fist_baked.usdc"):
        assert main(["render", str(demo_dir / name), "-o", str(tmp_path / name),
                     "--frames", "40", "--size", "128x128"]) == 0
    a = tmp_path / "hand_fist.usda" / "frame.0040.png"
    b = tmp_path / "hand_fist_baked.usdc" / "frame.0040.png"
    assert compare_images(a, b).passed


def test_turntable_exr_and_color_views(demo_dir, tmp_path):
    baked = str(demo_dir / "hand_fist_baked.usdc")
    assert main(["render", baked, "-o", str(tmp_path / "t"), "--turntable", "3",
                 "--size", "64x64", "--format", "exr"]) == 0
    views = sorted((tmp_path / "t").iterdir())
    assert [p.name for p in views] == [f"turntable.{i:03d}.exr" for i in range(3)]
    buf = read_image(views[0])
    assert buf.spec().format == oiio.HALF
    lin = np.asarray(buf.get_pixels(oiio.FLOAT))
    assert 0.0 <= lin.min() and lin.max() <= 1.0 and lin.std() > 0.01
    assert not compare_images(views[0], views[1]).passed  # the views differ
    for extra in (["--color", "weights"], ["--guides"]):
        sub = tmp_path / extra[0].strip("-")
        assert main(["render", baked, "-o", str(sub), "--frames", "48", "--size", "64x64",
                     *extra]) == 0
    assert main(["render", baked, "-o", str(tmp_path / "skin"), "--frames", "48",
                 "--size", "64x64"]) == 0
    skin = tmp_path / "skin" / "frame.0048.png"
    weights = pixels(tmp_path / "color" / "frame.0048.png").astype(float)
    assert not compare_images(skin, tmp_path / "color" / "frame.0048.png").passed
    assert not compare_images(skin, tmp_path / "guides" / "frame.0048.png").passed
    # sweep colours: a weights view is far more saturated than skin
    assert saturation(weights) > 1.5 * saturation(pixels(skin).astype(float))


@pytest.mark.parametrize("args, needle", [
    (["--size", "12"], "--size"),
    (["--color", "plaid"], "--color"),
    (["--frames", "500:510"], "--frames"),
    (["--turntable", "0"], "--turntable"),
    (["--turntable", "4", "--frames", "1:5"], "--frames"),
])
def test_render_bad_options_exit_2_with_one_line(demo_dir, tmp_path, capsys, args, needle):
    code = main(["render", str(demo_dir / "hand_fist_baked.usdc"), "-o", str(tmp_path / "x"),
                 *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and needle in err[0]


def test_render_the_real_hand(glb_path, tmp_path):
    rigged, anim = tmp_path / "r.usda", tmp_path / "a.usda"
    assert main(["rig", str(glb_path), "-o", str(rigged)]) == 0
    assert main(["animate", str(rigged), "--preset", "grasp", "-o", str(anim),
                 "--frames", "1:4"]) == 0
    out = tmp_path / "img"
    assert main(["render", str(anim), "-o", str(out), "--size", "128x128", "--guides",
                 "--color", "weights"]) == 0
    for p in sorted(out.iterdir()):
        assert 0.05 < coverage_of(pixels(p)) < 0.7, p.name
    rest = tmp_path / "rest"
    assert main(["render", str(rigged), "-o", str(rest), "--size", "64x64"]) == 0
    assert [p.name for p in rest.iterdir()] == ["rest.png"]


# --- the demo's images ---------------------------------------------------------------------


def test_demo_writes_a_turntable_and_a_sheet_with_the_hand_in_frame(demo_dir):
    spin = sorted((demo_dir / "turntable").glob("turntable.*.png"))
    frames = sorted((demo_dir / "frames").glob("frame.*.png"))
    assert len(spin) == 8 and len(frames) == 48
    assert (demo_dir / "turntable" / "sheet.png").exists()
    sheet = pixels(demo_dir / "frames" / "sheet.png")
    assert sheet.shape[1] == 7 * 256  # ceil(sqrt(48)) columns of 256 px
    for p in spin + frames:
        cover = coverage_of(pixels(p))
        assert 0.05 < cover < 0.7, f"{p.name}: the hand covers {cover:.1%}"


# --- usdhand compare -----------------------------------------------------------------------


def test_compare_an_image_with_itself_passes(capsys):
    assert main(["compare", str(GOLDEN / "fist.png"), str(GOLDEN / "fist.png")]) == 0
    out = capsys.readouterr().out
    for key in ("Mean error", "RMS error", "Peak SNR", "Max error", "pixels", "PASS"):
        assert key in out


def test_compare_two_poses_fails_and_writes_the_diff(tmp_path, capsys):
    diff = tmp_path / "diff.png"
    assert main(["compare", str(GOLDEN / "rest.png"), str(GOLDEN / "fist.png"),
                 "--diff", str(diff)]) == 1
    out = capsys.readouterr().out
    assert out.strip().endswith("FAIL")
    d = pixels(diff)
    assert d.shape == (256, 256, 3) and d.max() == 255 and (d == 0).all(axis=-1).mean() > 0.3


def test_compare_thresholds(tmp_path):
    img = pixels(GOLDEN / "fist.png").copy()
    img[10:14, 10:14] = np.clip(img[10:14, 10:14].astype(int) + 20, 0, 255)  # 16 pixels
    b = write_image(tmp_path / "b.png", img)
    a = GOLDEN / "fist.png"
    assert main(["compare", str(a), str(b)]) == 1  # 16 / 65536 = 0.024% > 0.02%
    assert main(["compare", str(a), str(b), "--failpercent", "0.05"]) == 0
    assert main(["compare", str(a), str(b), "--failpercent", "0.05", "--hardfail",
                 "0.05"]) == 1
    assert main(["compare", str(a), str(b), "--fail", "0.1"]) == 0
    r = compare_images(a, b, Thresholds(fail=0.1))
    assert r.status == "WARNING" and r.nwarn == 16 and r.maxpixel[:2] in [
        (x, y) for x in range(10, 14) for y in range(10, 14)]


def test_compare_folders_by_name(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    for name in ("rest.png", "fist.png"):
        (a / name).write_bytes((GOLDEN / name).read_bytes())
        (b / name).write_bytes((GOLDEN / name).read_bytes())
    assert main(["compare", str(a), str(b)]) == 0
    (b / "fist.png").write_bytes((GOLDEN / "grasp.png").read_bytes())
    assert main(["compare", str(a), str(b), "--diff", str(tmp_path / "d")]) == 1
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["fist.png", "rest.png"]
    (b / "fist.png").unlink()
    capsys.readouterr()
    assert main(["compare", str(a), str(b)]) == 1
    assert "no fist.png in" in capsys.readouterr().out


def test_compare_size_mismatch_fails(tmp_path):
    small = write_image(tmp_path / "s.png", np.zeros((8, 8, 3), np.uint8))
    assert main(["compare", str(GOLDEN / "fist.png"), str(small)]) == 1


@pytest.mark.parametrize("make", ["missing", "not_an_image", "file_and_folder", "bad_threshold",
                                  "diff_over_input"])
def test_compare_bad_input_exits_2_with_one_line(tmp_path, capsys, make):
    a = GOLDEN / "fist.png"
    extra = []
    if make == "bad_threshold":
        b, extra = a, ["--fail", "nan"]
    elif make == "diff_over_input":
        b = tmp_path / "b.png"
        b.write_bytes(a.read_bytes())
        extra = ["--diff", str(b)]
    elif make == "missing":
        b = tmp_path / "nope.png"
    elif make == "not_an_image":
        b = tmp_path / "junk.png"
        b.write_text("not a png")
    else:
        b = tmp_path
    before = b.read_bytes() if b.is_file() else None
    assert main(["compare", str(a), str(b), *extra]) == 2
    if before is not None:
        assert b.read_bytes() == before
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("usdhand compare: error:")


def test_world_transform_is_honoured(demo_dir, tmp_path):
    """Turn the hand's parent 90 degrees about the up axis (and move and scale it): its
    turntable is the original one a quarter turn on, mesh and guides alike."""
    from pxr import Gf, Sdf, Usd, UsdGeom

    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.subLayerPaths.append(str(demo_dir / "hand_fist_baked.usdc"))
    stage = Usd.Stage.Open(layer)
    root = UsdGeom.Xformable(stage.GetPrimAtPath("/Hand"))
    root.AddTranslateOp().Set(Gf.Vec3d(40.0, -12.0, 7.0))
    root.AddRotateYOp().Set(90.0)
    root.AddScaleOp().Set(Gf.Vec3f(2.5, 2.5, 2.5))
    moved = tmp_path / "moved.usda"
    layer.Export(str(moved))
    for name, src in (("a", demo_dir / "hand_fist_baked.usdc"), ("b", moved)):
        assert main(["render", str(src), "-o", str(tmp_path / name), "--turntable", "4",
                     "--size", "128x128", "--guides"]) == 0
    loose = Thresholds(fail=0.02, failpercent=2.0)  # guide facets turn with the world
    a0, b0, b1 = (tmp_path / d / f"turntable.{i:03d}.png" for d, i in (("a", 0), ("b", 0),
                                                                        ("b", 1)))
    assert compare_images(a0, b1, loose).passed
    assert not compare_images(a0, b0, loose).passed


def test_render_validates_the_rig_before_any_output(demo_dir, tmp_path, capsys):
    """An invalid rig (NaN sweep weights authored over a baked layer) is refused with one
    line and exit 2, and no image folder is created."""
    from pxr import Sdf, Usd, Vt

    broken = tmp_path / "broken.usda"
    layer = Sdf.Layer.CreateNew(str(broken))
    layer.subLayerPaths.append(str(demo_dir / "hand_fist_baked.usdc"))
    stage = Usd.Stage.Open(layer)
    mesh = next(p for p in stage.Traverse() if p.HasAPI("HandRigAPI"))
    weights = np.array(mesh.GetAttribute("primvars:hand:sweepWeights").Get())
    weights[7] = np.nan
    mesh.GetAttribute("primvars:hand:sweepWeights").Set(Vt.FloatArray.FromNumpy(weights))
    layer.Save()
    out = tmp_path / "renders"
    assert main(["render", str(broken), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "primvars:hand:sweepWeights" in err[0]
    assert not out.exists()
