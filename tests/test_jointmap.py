"""Joint-name mapping (usdhand.io.jointmap): aliases, side tags, DCC conventions, overrides,
joint-map files."""
from __future__ import annotations

import json

import pytest
from gltf_writer import WEBXR

from usdhand.anatomy import JOINT_NAMES
from usdhand.io.jointmap import (
    DEFAULT_ALIASES,
    detect_side,
    load_joint_map,
    match_joints,
    missing_joints,
    split_side,
)

pxr = pytest.importorskip("pxr")

from usdhand.usd.assetio import joint_paths  # noqa: E402


# ---------------------------------------------------------------------------------------------
# joint names
# ---------------------------------------------------------------------------------------------
def test_aliases_cover_all_joints():
    assert set(DEFAULT_ALIASES) == set(JOINT_NAMES)
    assert match_joints(list(JOINT_NAMES)) == {n: i for i, n in enumerate(JOINT_NAMES)}
    assert match_joints(joint_paths()) == {n: i for i, n in enumerate(JOINT_NAMES)}
    webxr = [WEBXR[c].upper() for c in JOINT_NAMES]
    assert match_joints(webxr) == {n: i for i, n in enumerate(JOINT_NAMES)}


def test_side_tags():
    assert split_side("mixamorig:RightHandIndex1") == ("HandIndex1", "right")
    assert split_side("f_index.01.L") == ("f_index.01", "left")
    assert split_side("r_handMeshNode") == ("handMeshNode", "right")
    assert split_side("ring-finger-tip") == ("ring-finger-tip", None)
    assert split_side("little_mp") == ("little_mp", None)
    assert split_side("Hand/Left_wrist") == ("wrist", "left")
    assert detect_side(["webxr-generic-hand-right.glb"]) == "right"
    assert detect_side(["brightness", "Mesh.001"]) is None
    assert detect_side(["LeftHandMesh"]) == "left"
    assert detect_side(["hand_L", "hand_R"]) is None


def test_dcc_conventions():
    mixamo = ["mixamorig:RightHand"] + [f"mixamorig:RightHand{f}{i}" for f in
                                         ("Thumb", "Index", "Middle", "Ring", "Pinky")
                                         for i in range(1, 5)]
    m = match_joints(mixamo)
    assert missing_joints(m) == ["index_cmc", "middle_cmc", "ring_cmc", "little_cmc"]
    assert mixamo[m["thumb_cmc"]].endswith("Thumb1") and mixamo[m["index_mp"]].endswith("Index1")
    assert mixamo[m["little_tip"]].endswith("Pinky4")
    rigify = ["hand.L", "thumb.01.L", "thumb.02.L", "thumb.03.L", "palm.01.L", "f_index.01.L",
              "f_index.02.L", "f_index.03.L", "palm.04.L", "f_pinky.03.L"]
    r = match_joints(rigify)
    assert rigify[r["wrist"]] == "hand.L" and rigify[r["index_cmc"]] == "palm.01.L"
    assert rigify[r["index_mp"]] == "f_index.01.L" and rigify[r["little_cmc"]] == "palm.04.L"
    assert rigify[r["little_dip"]] == "f_pinky.03.L" and rigify[r["thumb_ip"]] == "thumb.03.L"
    unreal = ["hand_r", "index_metacarpal_r", "index_01_r", "index_02_r", "thumb_01_r"]
    u = match_joints(unreal)
    assert u == {"wrist": 0, "thumb_cmc": 4, "index_cmc": 1, "index_mp": 2, "index_pip": 3}
    openxr = ["Wrist", "IndexProximal", "LittleTip", "ThumbDistal"]
    assert match_joints(openxr) == {"wrist": 0, "thumb_ip": 3, "index_mp": 1, "little_tip": 2}


def test_two_handed_skeleton_needs_side():
    names = ["Root/hand_l", "Root/hand_r", "Root/hand_l/index_01_l", "Root/hand_r/index_01_r"]
    with pytest.raises(ValueError, match="both hands"):
        match_joints(names)
    assert match_joints(names, side="right") == {"wrist": 1, "index_mp": 3}
    assert match_joints(names, side="left") == {"wrist": 0, "index_mp": 2}


def test_overrides():
    names = ["A/B", "A/B/C", "X/C", "wrist"]
    assert match_joints(names, overrides={"index_mp": "A/B/C"}) == {"wrist": 3, "index_mp": 1}
    assert match_joints(names, overrides={"index_mp": "b"}) == {"wrist": 3, "index_mp": 0}
    with pytest.raises(ValueError, match="several joints"):
        match_joints(names, overrides={"index_mp": "C"})
    with pytest.raises(ValueError, match="matches no joint"):
        match_joints(names, overrides={"index_mp": "Z"})
    with pytest.raises(ValueError, match="not a canonical joint"):
        match_joints(names, overrides={"pointer": "A/B"})
    # an override steals its joint from the automatic match
    assert match_joints(names, overrides={"index_tip": "wrist", "wrist": "A/B"}) == {
        "wrist": 0, "index_tip": 3}


def test_load_joint_map(tmp_path):
    p = tmp_path / "map.json"
    p.write_text(json.dumps({"index_mp": "Hand/Index1", "wrist": "Hand"}))
    assert load_joint_map(p) == {"index_mp": "Hand/Index1", "wrist": "Hand"}
    p.write_text(json.dumps({"index_mp": "Hand/Index1", "index_knuckle": "K"}))
    with pytest.raises(ValueError, match=r"map\.json.*index_knuckle"):
        load_joint_map(p)
    p.write_text("[1, 2]")
    with pytest.raises(ValueError, match=r"map\.json"):
        load_joint_map(p)
    p.write_text(json.dumps({"wrist": 3}))
    with pytest.raises(ValueError, match=r"map\.json.*wrist"):
        load_joint_map(p)
