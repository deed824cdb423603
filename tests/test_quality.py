"""The quality report: bones of a rigged hand, per-bone volumes, the report's rows and the
``usdhand quality`` verb on the sample hand and the skinned glTF hands."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import GLB_PREFIXES
from test_measure import cube, uv_sphere

from usdhand.anatomy import FINGERS
from usdhand.cli import main
from usdhand.geometry.measure import PartVolumes, welded_mesh
from usdhand.geometry.rotations import axis_angle_matrices
from usdhand.metrics import QualityMeter, parse_poses, parse_stacks, quality_report
from usdhand.rig.bones import BONE_INDEX, BONES, bone_graph, is_fold, triangle_bones, vertex_bones
from usdhand.rig.skeleton import JOINT_INDEX


@pytest.fixture(scope="module")
def coarse():
    """(rig, triangles) of a coarse sample hand (fast)."""
    from usdhand.rig.build import build_rig
    from usdhand.samplehand.hand import make_sample_hand

    asset = make_sample_hand(2000)
    return build_rig(asset), asset.triangles


@pytest.fixture(scope="module")
def rigged_sample(tmp_path_factory):
    """A rigged coarse sample hand written through the CLI."""
    d = tmp_path_factory.mktemp("quality")
    assert main(["sample", "-o", str(d / "hand.usda"), "--vertices", "2000"]) == 0
    assert main(["rig", str(d / "hand.usda"), "-o", str(d / "rigged.usda")]) == 0
    return d


def _rigid(points: np.ndarray) -> np.ndarray:
    rot = axis_angle_matrices(np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]),
                              np.array(1.1))
    return points @ rot.T + [3.0, -7.0, 2.5]


# --- per-part volumes -------------------------------------------------------------------

def test_part_volumes_of_a_sphere_split_at_the_equator():
    pts, tris = uv_sphere(1.0, 24, 48)
    z = pts[tris].mean(axis=1)[:, 2]
    parts = PartVolumes(tris, (z < 0).astype(int), 2)
    v = parts(pts)
    total = welded_mesh(pts, tris).volume(pts)
    # the equator is a planar loop: each half is exactly half the sphere (z symmetry)
    assert v == pytest.approx([total / 2, total / 2], rel=1e-12)
    assert parts(_rigid(pts)) == pytest.approx(v, rel=1e-10)


def test_part_volumes_add_up_and_a_cube_face_is_a_pyramid():
    pts, tris = cube(2.0)
    labels = np.zeros(12, dtype=int)
    labels[:2] = 1  # the face z = 0: its cap is itself, reversed, so the part is flat
    v = PartVolumes(tris, labels, 3)(pts)
    assert v.sum() == pytest.approx(8.0, rel=1e-12)
    assert v[1] == pytest.approx(0.0, abs=1e-12) and v[2] == 0.0


def test_bone_volumes_of_the_hand_add_up_rest_and_rigid_motion(coarse):
    rig, tris = coarse
    meter = QualityMeter(rig, tris)
    assert meter.mesh.closed
    assert meter.rest_parts.sum() == pytest.approx(meter.rest_volume, rel=1e-9)
    assert np.all(meter.rest_parts > 0)
    row = meter.measure(_rigid(rig.rest_points))
    assert abs(row.volume_change) < 1e-9
    assert max(abs(v) for v in row.segments.values()) < 1e-8
    assert row.pairs == 0 and row.fold_mm == 0.0 and row.contact_mm == 0.0
    assert row.edge_min == pytest.approx(1.0) and row.edge_max == pytest.approx(1.0)


# --- bones ------------------------------------------------------------------------------

def test_bone_graph_is_the_hand_tree():
    adj = bone_graph()
    assert len(BONES) == 16 and np.all(adj == adj.T) and np.all(np.diag(adj))
    assert (adj.sum() - len(BONES)) // 2 == len(BONES) - 1  # a tree: 15 links
    b = BONE_INDEX
    assert adj[b["palm"], b["index_proximal"]] and adj[b["palm"], b["thumb_metacarpal"]]
    assert adj[b["thumb_proximal"], b["thumb_distal"]]
    assert not adj[b["palm"], b["thumb_proximal"]]
    assert not adj[b["index_proximal"], b["middle_proximal"]]
    assert not adj[b["index_distal"], b["palm"]]


def test_triangle_bone_is_the_majority_else_the_first_corner():
    vb = np.array([0, 1, 1, 2])
    tris = np.array([[0, 1, 2], [1, 0, 2], [0, 0, 3], [0, 3, 1], [3, 0, 1]])
    assert list(triangle_bones(vb, tris)) == [1, 1, 0, 0, 2]
    pairs = np.array([[0, 1], [2, 4], [4, 0]])
    tb = np.array([BONE_INDEX["palm"], BONE_INDEX["index_proximal"],
                   BONE_INDEX["index_distal"]])
    assert list(is_fold(tb, np.array([[0, 1], [1, 2], [0, 2]]))) == [True, False, False]
    assert is_fold(tb, pairs[:0]).shape == (0,)


@pytest.mark.parametrize("which", ["sample", *GLB_PREFIXES])
def test_vertices_near_joints_get_their_bones(which, request):
    rig = request.getfixturevalue(f"{which}_rig")
    vb = vertex_bones(rig)
    p, j = rig.rest_points, rig.joint_positions
    counts = np.bincount(vb, minlength=len(BONES))
    assert np.all(counts > 0), dict(zip(BONES, counts))
    for f in FINGERS:
        tip = np.argsort(np.linalg.norm(p - j[JOINT_INDEX[f"{f}_tip"]], axis=1))[:10]
        assert np.all(vb[tip] == BONE_INDEX[f"{f}_distal"]), f
    wrist = np.argsort(np.linalg.norm(p - j[JOINT_INDEX["wrist"]], axis=1))[:10]
    assert np.all(vb[wrist] == BONE_INDEX["palm"])
    mid = 0.5 * (j[JOINT_INDEX["middle_pip"]] + j[JOINT_INDEX["middle_dip"]])
    near = np.argsort(np.linalg.norm(p - mid, axis=1))[:10]
    assert np.all(vb[near] == BONE_INDEX["middle_middle"])


def test_skin_bones_are_the_dominant_joints_bones():
    """A vertex's bone from its skin weights: the bone its heaviest joint drives."""
    from usdhand.anatomy import JOINT_NAMES
    from usdhand.rig.bones import skin_vertex_bones

    j = {n: i for i, n in enumerate(JOINT_NAMES)}
    idx = np.array([[j["wrist"], j["index_mp"]], [j["index_mp"], j["index_pip"]],
                    [j["index_dip"], j["index_pip"]], [j["thumb_cmc"], j["wrist"]],
                    [j["ring_cmc"], j["ring_mp"]], [j["thumb_ip"], 0]])
    w = np.array([[0.4, 0.6], [0.7, 0.3], [0.2, 0.8], [0.9, 0.1], [0.5, 0.4], [1.0, 0.0]])
    assert [BONES[b] for b in skin_vertex_bones(idx, w)] == [
        "index_proximal", "index_proximal", "index_middle", "thumb_metacarpal", "palm",
        "thumb_distal"]


def test_a_buckle_inside_one_bone_counts_as_fold(coarse):
    """Skin of one bone pushed through the other side of it: a same-bone intersection, in
    the fold figure, no contact."""
    rig, tris = coarse
    meter = QualityMeter(rig, tris)
    vb = vertex_bones(rig)
    j = rig.joint_positions
    mp, pip = j[JOINT_INDEX["middle_mp"]], j[JOINT_INDEX["middle_pip"]]
    axis = (pip - mp) / np.linalg.norm(pip - mp)
    palm_n = rig.frame.palm_normal
    p = rig.rest_points.copy()
    mine = np.flatnonzero(vb == BONE_INDEX["middle_proximal"])
    rel = p[mine] - 0.5 * (mp + pip)
    side, along = rel @ palm_n, np.abs(rel @ axis)
    width = 0.2 * np.linalg.norm(pip - mp)
    sel = (side > 0) & (along < width)  # the palmar skin of the bone's middle
    fall = 1.0 - along[sel] / width
    p[mine[sel]] -= (2.5 * np.abs(side).max() * fall)[:, None] * palm_n  # through its back
    row = meter.measure(p)
    assert row.same_mm > 0.0 and row.same_pairs > 0
    assert row.fold_mm >= row.same_mm and row.contact_mm == 0.0


# --- the report -------------------------------------------------------------------------

def test_report_rows_rest_and_fist(coarse):
    rig, tris = coarse
    rows = quality_report(rig, tris, ["rest", "fist"], [["sweep"], list(rig.deformers)])
    assert [(r.stack, r.pose) for r in rows] == [
        ("sweep", "rest"), ("sweep", "fist"),
        (",".join(rig.deformers), "rest"), (",".join(rig.deformers), "fist")]
    for r in rows:
        assert r.pairs == r.fold_pairs + r.contact_pairs
        assert set(r.segments) == set(BONES)
        assert r.palm is not None and r.palm["flipped"] >= 0
    for rest in rows[0], rows[2]:
        assert abs(rest.volume_change) < 1e-3 and rest.pairs == 0
        assert rest.edge_min == pytest.approx(1.0, abs=1e-4)
        assert rest.palm["thickness"] == pytest.approx(1.0, abs=1e-4)
    for fist in rows[1], rows[3]:
        # in a full fist the fingertips press into the palm: contact, the pose's
        assert fist.contact_mm > 10.0 and fist.contact_pairs > 0
        assert fist.edge_min < 1.0 < fist.edge_max
        assert fist.worst_segment[0] in BONES
    # rigid cross-sections alone lose volume in the bent joints
    assert rows[1].volume_change < -0.5 and rows[1].worst_segment[1] < -5.0


def test_parse_poses_and_stacks(monkeypatch):
    from usdhand.stages import registry

    assert parse_poses(None) == ["rest", "fist", "grasp"]
    assert parse_poses("fist, point") == ["fist", "point"]
    with pytest.raises(ValueError, match="unknown pose wave"):
        parse_poses("fist,wave")
    assert parse_poses("random0,random17") == ["random0", "random17"]
    with pytest.raises(ValueError, match="unknown pose randomx"):
        parse_poses("randomx")
    assert parse_stacks("sweep,palm; sweep", []) == [["sweep", "palm"], ["sweep"]]
    with pytest.raises(ValueError, match="unknown deformer 'nope'"):
        parse_stacks("sweep;nope", [])
    with pytest.raises(ValueError, match="empty stack"):
        parse_stacks("sweep;;palm", [])
    real = registry.available()
    monkeypatch.setattr(registry, "available", lambda: sorted(real + ["dqs", "lbs"]))
    assert parse_stacks(None, ["sweep", "palm"]) == [["sweep", "palm"], ["lbs"], ["dqs"]]
    monkeypatch.setattr(registry, "available", lambda: [n for n in real
                                                        if n not in ("lbs", "dqs")])
    assert parse_stacks(None, ["sweep"]) == [["sweep"]]


def test_random_poses_draw_every_dof_within_the_limits(coarse):
    """``random<seed>`` draws every DOF (the thumb's twist among them) within the rig's limits,
    the same pose for the same seed."""
    from usdhand.metrics import pose_angles

    rig = coarse[0]
    table = rig.dofs
    poses = np.concatenate([pose_angles(rig, f"random{k}") for k in range(20)])
    assert np.all(poses >= np.asarray(table.lower)) and np.all(poses <= np.asarray(table.upper))
    drawn = np.asarray(table.upper) > np.asarray(table.lower)
    assert np.all(np.ptp(poses, axis=0)[drawn] > 0)
    assert np.ptp(poses[:, list(table.names).index("thumb_cmc_rot")]) > 0
    assert np.array_equal(pose_angles(rig, "random3"), pose_angles(rig, "random3"))


# --- the CLI ----------------------------------------------------------------------------

def test_cli_table_and_json(rigged_sample, capsys):
    rigged = str(rigged_sample / "rigged.usda")
    assert main(["quality", rigged, "--deformers", "sweep;sweep,palm,crease"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].split()[:4] == ["stack", "pose", "volume", "%"]
    assert len(lines) == 2 + 2 * 3
    assert [ln.split()[1] for ln in lines[2:]] == ["rest", "fist", "grasp"] * 2
    assert main(["quality", rigged, "--poses", "fist", "--deformers", "sweep", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 1
    assert set(rows[0]) == {"stack", "pose", "bones", "volume_change", "same_mm", "fold_mm",
                            "contact_mm", "pairs", "same_pairs", "fold_pairs",
                            "contact_pairs", "edge_min", "edge_median", "edge_max",
                            "segments", "palm"}
    assert rows[0]["bones"] == "sweep"  # the sample hand has no skin weights
    assert main(["quality", rigged, "--poses", "fist,random3", "--deformers", "sweep",
                 "--bones"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].split() == ["bone", "#1", "fist", "#1", "random3"]
    assert [ln.split()[0] for ln in lines[2:2 + len(BONES)]] == list(BONES)
    assert lines[-1] == "#1: sweep"
    assert rows[0]["stack"] == "sweep" and rows[0]["pose"] == "fist"
    assert set(rows[0]["segments"]) == set(BONES)
    assert set(rows[0]["palm"]) == {"thickness", "crumple", "flipped"}


@pytest.mark.parametrize("args,needle", [
    (["--deformers", "sweep;nope"], "unknown deformer 'nope'"),
    (["--poses", "fist,wave"], "unknown pose wave"),
])
def test_cli_bad_options_are_one_line_exit_2(rigged_sample, capsys, args, needle):
    assert main(["quality", str(rigged_sample / "rigged.usda"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and err[0].startswith("usdhand quality: error:")


def test_cli_bad_inputs_are_one_line_exit_2(rigged_sample, tmp_path, capsys):
    broken = tmp_path / "broken.usda"
    broken.write_text("#usda 1.0\nthis is not usd\n")
    cases = [(rigged_sample / "hand.usda", "run `usdhand rig` first"),
             (tmp_path / "nope.usda", "nope.usda: no such file"),
             (broken, "broken.usda")]
    for path, needle in cases:
        assert main(["quality", str(path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err


def test_cli_help():
    r = subprocess.run([sys.executable, "-m", "usdhand.cli", "quality", "--help"],
                       capture_output=True, text=True, check=False)
    assert r.returncode == 0 and "--deformers" in r.stdout and "--json" in r.stdout


def test_cli_on_the_gltf_hand(glb_hand, glb_path, tmp_path, capsys):
    """A skinned glTF hand, from the .glb itself (rigged in memory) and from its rigged layer:
    the same figures."""
    rigged = tmp_path / "rigged.usda"
    assert main(["rig", str(glb_path), "-o", str(rigged)]) == 0
    capsys.readouterr()
    out = []
    for src in (glb_path, rigged):
        assert main(["quality", str(src), "--poses", "rest,fist", "--json"]) == 0
        out.append(json.loads(capsys.readouterr().out))
    for a, b in zip(*out):
        assert a["stack"] == b["stack"] and a["pose"] == b["pose"]
        assert a["volume_change"] == pytest.approx(b["volume_change"], abs=1e-3)
        assert a["contact_mm"] == pytest.approx(b["contact_mm"], rel=1e-3, abs=1e-3)
    rest, fist = out[1][0], out[1][1]
    assert rest["pairs"] == 0 and abs(rest["volume_change"]) < 1e-3
    assert fist["contact_mm"] > 10.0 and abs(fist["volume_change"]) < 1.0
    if glb_hand == "shared":  # the real hand's fist loses a little (the generated one: +0.18%)
        assert fist["volume_change"] < 0


def test_json_rows_have_no_nan(coarse):
    rig, tris = coarse
    row = QualityMeter(rig, tris).measure(rig.rest_points, "sweep", "rest")
    row.palm["thickness"] = float("nan")
    text = json.dumps(row.as_dict(), allow_nan=False)
    assert json.loads(text)["palm"]["thickness"] is None


def test_open_mesh_has_no_volume_change(coarse):
    from usdhand.metrics import format_table

    rig, tris = coarse
    meter = QualityMeter(rig, tris[:-3])  # a hole: the welded mesh is not closed
    assert not meter.mesh.closed
    row = meter.measure(rig.rest_points, "sweep", "rest")
    assert row.volume_change is None and row.pairs == 0
    assert format_table([row]).splitlines()[2].split()[2] == "n/a"


def test_volume_colors_follow_the_change(sample_rig):
    """``--color volume``: grey at rest; a bone blown up by 5% turns towards red, its skin
    away from the borders most, and the bones far from it stay grey; a bone squeezed turns
    towards blue."""
    from usdhand.render.colors import BASE_COLOR, GAIN_COLOR, LOSS_COLOR, VolumeColors
    from usdhand.rig.bones import BONE_INDEX, sweep_vertex_bones

    rig = sample_rig
    paint = VolumeColors(rig)
    np.testing.assert_allclose(paint(rig.rest_points), np.tile(BASE_COLOR, (rig.n_points, 1)),
                               atol=1e-9)
    bones = sweep_vertex_bones(rig)
    for scale, towards in ((1.05 ** (1 / 3), GAIN_COLOR), (0.95 ** (1 / 3), LOSS_COLOR)):
        mine = bones == BONE_INDEX["middle_middle"]
        points = rig.rest_points.copy()
        centre = points[mine].mean(axis=0)
        points[mine] = centre + scale * (points[mine] - centre)
        change = paint.change(points)
        figure = QualityMeter(rig, rig.triangles).measure(points).segments["middle_middle"]
        assert abs(figure) > 2.0 and np.sign(figure) == np.sign(scale - 1)
        peak = change[mine].max() if scale > 1 else change[mine].min()
        assert peak == pytest.approx(figure, rel=1e-9)  # mid-bone: the bone's own figure
        far = bones == BONE_INDEX["thumb_distal"]
        assert np.abs(change[far]).max() < 1e-6
        colors = paint(points)
        mid = mine & (np.abs(change - peak) < 1e-9)
        assert mid.sum() > 20
        k = abs(peak) / 10.0
        np.testing.assert_allclose(colors[mid], np.tile((1 - k) * BASE_COLOR + k * towards,
                                                        (mid.sum(), 1)), atol=1e-9)
