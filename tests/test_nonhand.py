"""A mesh that is not a hand around its skeleton is refused at rig time (usdhand.rig.fit):
by ``build_rig`` with a :class:`NotAHandError` naming the input and the finger, and by
``usdhand rig`` with exit 2 and one line; real hands (the sample hand at several sizes and
scales, both sides, and the real glTF hand) still rig."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import usdhand
from usdhand.anatomy import FINGERS
from usdhand.cli import main
from usdhand.errors import RigError
from usdhand.rig.build import build_rig
from usdhand.rig.fit import (
    ENCLOSED_FRACTION,
    NotAHandError,
    PhalangesEnclosed,
    TriangleSpheres,
    phalanges,
    validate_fit,
)
from usdhand.rig.skeleton import hand_frame


def grid_box(lo, hi, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A closed box from ``lo`` to ``hi`` with n x n quads (two triangles each) a face."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    pts: list[np.ndarray] = []
    index: dict[tuple, int] = {}
    tris = []

    def vertex(p):
        key = tuple(np.round(p, 9))
        if key not in index:
            index[key] = len(pts)
            pts.append(p)
        return index[key]

    for ax in range(3):
        u, w = [a for a in range(3) if a != ax]
        for side in (lo[ax], hi[ax]):
            for i in range(n):
                for j in range(n):
                    q = []
                    for di, dj in ((0, 0), (1, 0), (1, 1), (0, 1)):
                        p = np.empty(3)
                        p[ax] = side
                        p[u] = lo[u] + (hi[u] - lo[u]) * (i + di) / n
                        p[w] = lo[w] + (hi[w] - lo[w]) * (j + dj) / n
                        q.append(vertex(p))
                    tris += [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]
    return np.array(pts), np.array(tris)


def uv_sphere(centre, radius: float, n: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """A closed UV sphere (n rings of 2n quads, fans at the poles)."""
    th = np.linspace(0, np.pi, n + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, 2 * n, endpoint=False)
    t, p = np.meshgrid(th, ph, indexing="ij")
    ring = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1)
    pts = np.vstack([[0, 0, 1], ring.reshape(-1, 3), [0, 0, -1]]) * radius + centre
    m, last = 2 * n, len(pts) - 1
    tris = [[0, 1 + j, 1 + (j + 1) % m] for j in range(m)]
    for i in range(n - 2):
        for j in range(m):
            a, b = 1 + i * m + j, 1 + i * m + (j + 1) % m
            tris += [[a, a + m, b + m], [a, b + m, b]]
    base = 1 + (n - 2) * m
    tris += [[last, base + (j + 1) % m, base + j] for j in range(m)]
    return pts, np.array(tris)


@pytest.fixture(scope="module")
def sample():
    return usdhand.make_sample_hand(1500, "right")


def carrying(asset, points, triangles, name):
    """``asset``'s skeleton on another mesh."""
    return dataclasses.replace(
        asset, points=np.asarray(points, float), face_counts=np.full(len(triangles), 3),
        face_indices=np.asarray(triangles).ravel(), normals=None, uvs=None,
        skin_indices=None, skin_weights=None, name=name, source=f"{name}.usda")


def non_hands(sample) -> dict:
    joints = sample.joint_positions
    lo, hi = sample.points.min(axis=0), sample.points.max(axis=0)
    length = float(np.linalg.norm(joints[15] - joints[0]))  # wrist to middle tip
    return {
        "box": grid_box(lo, hi, 1),           # the sample hand's bounding box
        "densebox": grid_box(lo, hi, 60),     # the same, 21,602 vertices
        "cube": grid_box(-np.ones(3), np.ones(3), 4),
        "farsphere": uv_sphere(joints.mean(axis=0) + 1000 * length, 0.5 * length),
        "sphere": uv_sphere(joints.mean(axis=0), 0.6 * length, 40),  # around the skeleton
    }


CASES = ["box", "densebox", "cube", "farsphere", "sphere"]


@pytest.mark.parametrize("case", CASES)
def test_build_rig_refuses_a_mesh_that_is_not_a_hand(sample, case):
    pts, tris = non_hands(sample)[case]
    with pytest.raises(NotAHandError) as err:
        build_rig(carrying(sample, pts, tris, case))
    msg = str(err.value)
    assert isinstance(err.value, RigError) and "\n" not in msg
    assert msg.startswith(f"{case}.usda: not a hand around its skeleton: ")
    finger = msg.split(": ")[2]
    assert finger in FINGERS + ("wrist",), msg


@pytest.mark.parametrize("case", ["box", "cube", "farsphere"])
def test_usdhand_rig_refuses_it_in_one_line(sample, case, tmp_path, capsys):
    pts, tris = non_hands(sample)[case]
    src, out = tmp_path / f"{case}.usda", tmp_path / "rigged.usda"
    usdhand.write_sample(carrying(sample, pts, tris, case), str(src))
    assert main(["rig", str(src), "-o", str(out)]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines()
             if not ln.startswith("usdhand: warning")]
    assert len(lines) == 1 and lines[0].startswith("usdhand rig: error: "), lines
    assert str(src) in lines[0] and "not a hand around its skeleton" in lines[0], lines[0]
    assert not out.exists()


def test_the_enclosure_rule_alone_refuses_a_dense_box(sample):
    """The dense box has vertices near most phalanges; only the enclosure rule says that its
    flat faces are no finger's skin (rays across the fingers miss them sideways)."""
    pts, tris = non_hands(sample)["densebox"]
    frame = hand_frame(sample.joint_positions, "right")
    found = validate_fit(pts, tris, sample.joint_positions, frame, [PhalangesEnclosed()])
    assert {p.where for p in found} >= {"index", "middle", "ring"}
    spheres = TriangleSpheres(pts, tris)
    for f in ("index", "middle", "ring"):
        worst = min(spheres.enclosed_fraction(sample.joint_positions[a],
                                              sample.joint_positions[b], frame.palm_normal)
                    for _, a, b in phalanges(f))
        assert worst < ENCLOSED_FRACTION


@pytest.mark.parametrize("vertices,side,scale", [(1000, "right", 1.0), (1500, "left", 1.0),
                                                 (7500, "left", 1.0), (3000, "right", 1.0),
                                                 (1500, "right", 1e-3), (1500, "left", 1e3)])
def test_sample_hands_fit(vertices, side, scale):
    """Every rule passes on the sample hand, whatever its resolution, side and scale, and
    every phalanx is enclosed by more than the required fraction of rays."""
    a = usdhand.make_sample_hand(vertices, side)
    pts, joints = a.points * scale, a.joint_positions * scale
    frame = hand_frame(joints, side)
    assert validate_fit(pts, a.triangles, joints, frame) == []
    spheres = TriangleSpheres(pts, a.triangles)
    for f in FINGERS:
        for _, i, j in phalanges(f):
            assert spheres.enclosed_fraction(joints[i], joints[j], frame.palm_normal) >= 0.9


def test_the_real_hand_fits_and_rigs(glb_asset, glb_rig):
    frame = hand_frame(glb_asset.joint_positions, glb_asset.side)
    assert validate_fit(glb_asset.points, glb_asset.triangles, glb_asset.joint_positions,
                        frame) == []
    assert glb_rig.palm is not None and "palm" in glb_rig.deformers


def test_the_sample_hands_rig_with_a_palm(sample_rig):
    assert sample_rig.palm is not None and "palm" in sample_rig.deformers


def test_a_skeleton_far_from_its_mesh_names_the_joint(sample):
    """The sample hand with its skeleton moved by 2 hand lengths: the bounds rule names the
    first joint outside."""
    moved = dataclasses.replace(sample, joint_positions=sample.joint_positions
                                + [0.0, 2 * 18.42, 0.0], source="moved.usda")
    with pytest.raises(NotAHandError, match=r"^moved\.usda: not a hand around its skeleton: "
                       r"wrist: joint wrist lies [\d.]+ hand lengths outside"):
        build_rig(moved)

