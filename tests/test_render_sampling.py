"""Render speed paths that must not change what a render means: FXAA in place of
multisampling, pyrender's framebuffer with a chosen sample count, lazy package imports."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from usdhand.cli import main
from usdhand.deformers.stack import deform
from usdhand.render.antialias import fxaa
from usdhand.render.compare import Thresholds, compare_arrays


def _half_plane(size: int, supersample: int = 1) -> np.ndarray:
    """A light plane over a dark one, split by a shallow slanted line (a staircase when
    drawn with one sample per pixel); ``supersample`` > 1 averages that many samples per
    axis: the anti-aliased truth."""
    n = size * supersample
    y, x = (np.mgrid[0:n, 0:n] + 0.5) / supersample  # sample centres
    inside = (y - 0.21 * x - 0.3 * size) > 0
    img = np.where(inside[..., None], [220.0, 170.0, 150.0], [51.0, 54.0, 61.0])
    img = img.reshape(size, supersample, size, supersample, 3).mean(axis=(1, 3))
    return np.round(img).astype(np.uint8)


def test_fxaa_moves_an_aliased_edge_towards_its_true_coverage():
    aliased, truth = _half_plane(96), _half_plane(96, supersample=8)
    smoothed = fxaa(aliased)
    def err(img):
        return np.abs(img.astype(float) - truth).mean()

    assert err(smoothed) < 0.5 * err(aliased)  # 0.37 measured
    # only pixels at the edge change; flat regions keep their exact colour
    changed = np.any(smoothed != aliased, axis=-1)
    near_edge = np.any(truth != aliased, axis=-1)
    near_edge = near_edge | np.roll(near_edge, 1, 0) | np.roll(near_edge, -1, 0)
    assert changed.any() and not (changed & ~near_edge).any()


def test_fxaa_leaves_flat_and_smooth_images_alone():
    flat = np.full((32, 48, 3), 120, np.uint8)
    assert np.array_equal(fxaa(flat), flat)
    ramp = np.repeat(np.linspace(40, 200, 64)[None, :, None], 32, 0).repeat(3, 2)
    ramp = np.round(ramp).astype(np.uint8)  # a shading gradient, no edges
    assert np.array_equal(fxaa(ramp), ramp)


def _fist(sample_asset, sample_rig):
    from usdhand.geometry.mesh import triangulate, weld

    pts = deform(sample_rig, {"index_mp_flex": 70.0, "middle_mp_flex": 70.0})[0]
    return (triangulate(sample_asset.face_counts, sample_asset.face_indices),
            weld(sample_rig.rest_points)[0], pts, sample_asset.up_axis)


def test_tuned_renderer_with_4_samples_is_pyrenders_own(sample_asset, sample_rig):
    """The subclass with 4 samples draws pyrender 0.1.45's fixed 4x pipeline pixel for pixel,
    and its coverage is pyrender's depth > 0."""
    from usdhand.render.glplatform import pyrender
    from usdhand.render.scene import Framing, HandRenderer

    tris, seam, pts, up = _fist(sample_asset, sample_rig)
    with HandRenderer(tris, (128, 96), seam, samples=4) as r:
        r.set_hand(pts)
        ours, mask = r.render(Framing.of(pts, up))
    stock = pyrender().OffscreenRenderer(128, 96)  # the same scene, camera where r left it
    try:
        color, depth = stock.render(r.scene)
    finally:
        stock.delete()
    assert np.array_equal(ours, color)
    assert np.array_equal(mask, depth > 0)


def test_fixed_light_counts_follow_the_scene(sample_asset, sample_rig):
    """The mesh program with constant light counts lights like pyrender's own, also after a
    light is added (a new program for the new counts)."""
    from usdhand.render.glplatform import pyrender
    from usdhand.render.offscreen import FixedLightsProgram
    from usdhand.render.scene import Framing, HandRenderer

    pr = pyrender()
    tris, seam, pts, up = _fist(sample_asset, sample_rig)
    framing = Framing.of(pts, up)
    with HandRenderer(tris, (96, 96), seam, samples=4) as r:
        r.set_hand(pts)
        three, _ = r.render(framing)
        r.scene.add(pr.PointLight(color=np.ones(3), intensity=40.0),
                    pose=r.scene.get_pose(r.camera_node))
        four, _ = r.render(framing)
        programs = list(r.renderer._renderer._program_cache._program_cache.values())
    assert sum(isinstance(p, FixedLightsProgram) for p in programs) == 2
    assert not np.array_equal(three, four)  # the point light shows
    stock = pr.OffscreenRenderer(96, 96)
    try:
        color, _ = stock.render(r.scene)
    finally:
        stock.delete()
    assert np.abs(color.astype(int) - four).max() <= 1


def test_one_sample_with_fxaa_looks_like_multisampling(sample_asset, sample_rig):
    """FXAA changes edges only: against 4x multisampling, the shading everywhere else is
    the same, and few pixels differ visibly; without FXAA the edges are further off."""
    from usdhand.render.scene import Framing, HandRenderer

    tris, seam, pts, up = _fist(sample_asset, sample_rig)
    images, masks = {}, {}
    for samples in (4, 0):
        with HandRenderer(tris, (256, 256), seam, samples=samples) as r:
            r.set_hand(pts)
            images[samples], masks[samples] = r.render(Framing.of(pts, up))
            if samples == 0:  # the raw single-sampled image, no FXAA
                images["raw"], _ = r.render(Framing.of(pts, up), finish=False)
    assert 0.05 < masks[0].mean() < 0.7
    assert abs(masks[0].mean() - masks[4].mean()) < 0.01
    # measured: 0.26% of the pixels over 0.1 with FXAA, 0.59% without (256x256, llvmpipe)
    visible = Thresholds(fail=0.1, failpercent=0.45)
    near = compare_arrays(images[4], images[0], visible)
    assert near.passed, near.report()
    raw = compare_arrays(images[4], images["raw"], visible)
    assert not raw.passed and near.rms_error < 0.8 * raw.rms_error, raw.report()


def test_render_samples_option(demo_dir, tmp_path, capsys):
    out = tmp_path / "ms"
    assert main(["render", str(demo_dir / "hand_fist_baked.usdc"), "-o", str(out),
                 "--frames", "48", "--size", "64x64", "--samples", "4"]) == 0
    assert (out / "frame.0048.png").exists()
    assert main(["render", str(demo_dir / "hand_fist_baked.usdc"), "-o", str(out),
                 "--samples", "-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--samples -1" in err[0]


@pytest.mark.parametrize("code", [
    # the package registers the schema and nothing heavy until a name is used
    ("import sys, usdhand\n"
    "from pxr import Usd\n"
    "assert Usd.SchemaRegistry().FindAppliedAPIPrimDefinition('HandRigAPI')\n"
    "heavy = {'pyrender', 'scipy.interpolate', 'usdhand.rig.build', 'usdhand.usd.bake'}\n"
    "assert not heavy & set(sys.modules), heavy & set(sys.modules)\n"
    "assert usdhand.build_rig.__module__ == 'usdhand.rig.build'\n"
    "assert set(usdhand.__all__) <= set(dir(usdhand))\n"
    "ns = {}\n"
    "exec('from usdhand import *', ns)\n"
    "assert callable(ns['bake']) and ns['DOF_NAMES']\n"),
    # the render verb does not load the rig builder or the importers
    ("import sys\n"
    "import usdhand.cli, usdhand.render.job\n"
    "loaded = {'usdhand.rig.build', 'usdhand.io.loaders', 'usdhand.samplehand.hand'} & "
    "set(sys.modules)\n"
    "assert not loaded, loaded\n"),
])
def test_imports_are_lazy(code):
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=False)
    assert proc.returncode == 0, proc.stderr
    with pytest.raises(AttributeError):
        import usdhand

        usdhand.no_such_name  # noqa: B018
