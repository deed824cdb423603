"""Hand-tracking files: the readers and writers of WebXR/OpenXR joint poses, MediaPipe world
landmarks and CSV round-trip exactly; every bad-input rule of the formats is one
TrackingError line naming the file, the frame (index and time) and the joint; reading is
bounded (file size, frames, rows, JSON depth) and never opens a FIFO."""
from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from tracking_hands import dump, recording

import usdhand.tracking.bounds as bounds
import usdhand.tracking.csvfile as csvfile
import usdhand.tracking.fields as fields
from usdhand.errors import TrackingError, UsdhandError
from usdhand.tracking import read, write
from usdhand.tracking.jointnames import OPENXR_JOINTS, WEBXR_JOINTS, canonical_name
from usdhand.tracking.writers import mediapipe_document, webxr_document

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def webxr_seq():
    return recording("webxr", 5)


@pytest.fixture(scope="module")
def webxr_doc(webxr_seq):
    return webxr_document(webxr_seq, "webxr")


def _bad(tmp_path, doc, *, frame=None, time=None, joint=None, match=""):
    """Reading ``doc`` raises one TrackingError line naming the file, frame, time, joint."""
    path = dump(tmp_path / "bad.json", doc)
    with pytest.raises(TrackingError) as info:
        read(path)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(path)
    if frame is not None:
        assert f"frame {frame}" in msg
    if time is not None:
        assert f"time {time:g} s" in msg
    if joint is not None:
        assert f"joint {joint}" in msg
    assert match in msg
    assert isinstance(info.value, UsdhandError)
    return msg


# ---- round trips ---------------------------------------------------------------------------

@pytest.mark.parametrize("family,fmt", [("webxr", "webxr-hand"), ("openxr", "openxr-hand"),
                                        ("mediapipe", "mediapipe-hand"), ("webxr", "csv"),
                                        ("openxr", "csv"), ("mediapipe", "csv")])
def test_write_read_round_trip_is_exact(tmp_path, family, fmt):
    seq = recording(family, 6, seed=3)
    seq.radii = np.full(seq.positions.shape[:2], 0.01) if family != "mediapipe" else None
    path = tmp_path / f"hand.{'csv' if fmt == 'csv' else 'json'}"
    write(path, seq, fmt)
    back = read(path)
    assert back.family == family and back.joints == seq.joints
    assert back.handedness == seq.handedness == "right"
    np.testing.assert_array_equal(back.times, seq.times)
    np.testing.assert_array_equal(back.positions, seq.positions)
    assert back.tracked.all()
    if family == "mediapipe":
        assert back.orientations is None
    else:
        np.testing.assert_allclose(back.orientations, seq.orientations, atol=1e-15)
        np.testing.assert_array_equal(back.radii, seq.radii)


def test_openxr_written_as_webxr_drops_palm(tmp_path):
    seq = recording("openxr", 3)
    write(tmp_path / "h.json", seq, "webxr-hand")
    back = read(tmp_path / "h.json")
    assert back.family == "webxr"
    np.testing.assert_array_equal(back.positions, seq.positions[:, 1:])


def test_wrong_family_is_refused(tmp_path):
    with pytest.raises(TrackingError, match="cannot be written as webxr-hand"):
        write(tmp_path / "h.json", recording("mediapipe", 2), "webxr-hand")


def test_openxr_spellings():
    assert canonical_name("XR_HAND_JOINT_INDEX_PROXIMAL_EXT") == "index-finger-phalanx-proximal"
    assert canonical_name("index_proximal") == "index-finger-phalanx-proximal"
    assert canonical_name("little_tip") == "pinky-finger-tip"
    assert canonical_name("XR_HAND_JOINT_THUMB_DISTAL_EXT") == "thumb-phalanx-distal"
    assert canonical_name("XR_HAND_JOINT_PALM_EXT") == "palm"
    assert canonical_name("thumb_intermediate") is None  # the thumb has no intermediate
    assert canonical_name("index_knuckle") is None


def test_openxr_file_with_openxr_names(tmp_path, webxr_seq):
    seq = recording("openxr", 3)
    doc = webxr_document(seq, "openxr")
    spelled = {}
    for k, name in enumerate(OPENXR_JOINTS):
        parts = name.replace("-finger", "").replace("phalanx-", "").replace("pinky", "little")
        spelled[name] = (f"XR_HAND_JOINT_{parts.replace('-', '_').upper()}_EXT" if k % 2
                         else parts.replace("-", "_"))
    for frame in doc["frames"]:
        frame["joints"] = {spelled[n]: v for n, v in frame["joints"].items()}
    back = read(dump(tmp_path / "o.json", doc))
    assert back.family == "openxr" and back.joints[0] == "palm"
    np.testing.assert_array_equal(back.positions, seq.positions)


def _with_matrices(doc: dict, frames=(0,)) -> dict:
    """``doc`` with the joints of ``frames`` given by matrices too (column-major, the
    translation at 12-14; the poses kept)."""
    for f in frames:
        for entry in doc["frames"][f]["joints"].values():
            m = np.eye(4)
            m[:3, :3] = Rotation.from_quat(entry["orientation"]).as_matrix()
            m[:3, 3] = entry["position"]
            entry["matrix"] = m.T.ravel().tolist()
    return doc


def test_matrix_poses_column_major(tmp_path, webxr_seq, webxr_doc):
    doc = _with_matrices(copy.deepcopy(webxr_doc), range(len(webxr_doc["frames"])))
    for f, frame in enumerate(doc["frames"]):
        for k, entry in enumerate(frame["joints"].values()):
            if (k + f) % 3 == 0:  # a matrix alone
                del entry["position"], entry["orientation"]
            elif (k + f) % 3 == 1:  # a matrix and a position
                del entry["orientation"]
    back = read(dump(tmp_path / "m.json", doc))
    np.testing.assert_allclose(back.positions, webxr_seq.positions, atol=1e-15)
    dots = np.abs(np.sum(back.orientations * webxr_seq.orientations, axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-12)


# ---- untracked joints and frames ------------------------------------------------------------

def test_untracked_joints_filled_linearly_and_held(tmp_path, webxr_seq, webxr_doc):
    doc = copy.deepcopy(webxr_doc)
    name = "index-finger-tip"
    doc["frames"][0]["joints"][name] = {"tracked": False}  # held from frame 1
    del doc["frames"][2]["joints"][name]  # linear between frames 1 and 3
    with pytest.warns(UserWarning, match=r"2 of 5 frames had untracked joints"):
        back = read(dump(tmp_path / "gap.json", doc))
    j = back.joint(name)
    p = webxr_seq.positions[:, j]
    np.testing.assert_allclose(back.positions[0, j], p[1])
    np.testing.assert_allclose(back.positions[2, j], 0.5 * (p[1] + p[3]))
    assert back.tracked.sum() == back.tracked.size - 2 and back.filled_frames == 2
    q = Rotation.from_quat(back.orientations[2, j])
    mid = Rotation.from_quat(webxr_seq.orientations[[1, 3], j])
    half = mid[0] * Rotation.from_rotvec(0.5 * (mid[0].inv() * mid[1]).as_rotvec())
    assert (q.inv() * half).magnitude() < 1e-9  # slerped halfway


def test_joint_never_tracked(tmp_path, webxr_doc):
    doc = copy.deepcopy(webxr_doc)
    for frame in doc["frames"]:
        del frame["joints"]["thumb-tip"]
    _bad(tmp_path, doc, joint="thumb-tip", match="not tracked in any frame")


def test_mediapipe_score_fewer_landmarks_and_mirrored(tmp_path):
    seq = recording("mediapipe", 5)
    doc = mediapipe_document(seq)
    doc["frames"][1]["score"] = 0.3
    doc["frames"][3]["hand_world_landmarks"] = doc["frames"][3]["hand_world_landmarks"][:20]
    path = dump(tmp_path / "mp.json", doc)
    with pytest.warns(UserWarning, match="2 of 5 frames"):
        back = read(path)
    assert not back.tracked[1].any() and not back.tracked[3].any() and back.tracked[0].all()
    np.testing.assert_allclose(back.positions[1], 0.5 * (seq.positions[0] + seq.positions[2]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert read(path, score_threshold=0.2, warn=False).tracked[1].all()
    doc["mirrored"] = True
    assert read(dump(tmp_path / "mirror.json", doc), warn=False).handedness == "left"
    doc["mirrored"] = "yes"
    _bad(tmp_path, doc, match="'mirrored' must be true or false")


def test_mediapipe_too_many_landmarks(tmp_path):
    doc = mediapipe_document(recording("mediapipe", 3))
    doc["frames"][2]["hand_world_landmarks"].append({"x": 0, "y": 0, "z": 0})
    _bad(tmp_path, doc, frame=2, time=2 / 90, match="22 landmarks")


# ---- the bad-input rules ---------------------------------------------------------------------

def test_unknown_joint_name(tmp_path, webxr_doc):
    doc = copy.deepcopy(webxr_doc)
    doc["frames"][3]["joints"]["index-finger-knuckle"] = doc["frames"][3]["joints"]["wrist"]
    _bad(tmp_path, doc, frame=3, time=3 / 90, joint="index-finger-knuckle",
         match="unknown joint name")


def test_palm_in_a_webxr_file(tmp_path, webxr_doc):
    doc = copy.deepcopy(webxr_doc)
    doc["frames"][0]["joints"]["palm"] = doc["frames"][0]["joints"]["wrist"]
    _bad(tmp_path, doc, frame=0, joint="palm", match="openxr-hand")


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf")])
@pytest.mark.parametrize("field", ["position", "orientation"])
def test_nan_and_infinity(tmp_path, webxr_doc, field, value):
    doc = copy.deepcopy(webxr_doc)
    doc["frames"][2]["joints"]["ring-finger-tip"][field][1] = value
    _bad(tmp_path, doc, frame=2, time=2 / 90, joint="ring-finger-tip", match="NaN or infinity")


def test_position_out_of_range(tmp_path, webxr_doc):
    doc = copy.deepcopy(webxr_doc)
    doc["frames"][2]["joints"]["wrist"]["position"][0] = 1e300
    _bad(tmp_path, doc, frame=2, time=2 / 90, joint="wrist", match="out of range")


def test_nan_in_mediapipe_landmark(tmp_path):
    doc = mediapipe_document(recording("mediapipe", 3))
    doc["frames"][1]["hand_world_landmarks"][7]["z"] = float("nan")
    _bad(tmp_path, doc, frame=1, time=1 / 90, joint="7", match="NaN or infinity")


def test_non_unit_quaternion(tmp_path, webxr_doc):
    doc = copy.deepcopy(webxr_doc)
    q = np.array(doc["frames"][4]["joints"]["pinky-finger-tip"]["orientation"])
    doc["frames"][4]["joints"]["pinky-finger-tip"]["orientation"] = (q * 1.002).tolist()
    _bad(tmp_path, doc, frame=4, time=4 / 90, joint="pinky-finger-tip",
         match="not a unit quaternion")
    doc["frames"][4]["joints"]["pinky-finger-tip"]["orientation"] = (q * 1.0009).tolist()
    read(dump(tmp_path / "ok.json", doc))  # within 1e-3: accepted, normalized


@pytest.mark.parametrize("change,why", [
    (lambda m: m @ np.diag([1.1, 1.0, 1.0, 1.0]), "not orthonormal"),
    (lambda m: m @ np.array([[1, 0.2, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]),
     "not orthonormal"),
    (lambda m: m @ np.diag([-1.0, 1.0, 1.0, 1.0]), "determinant"),
    (lambda m: m + np.array([[0, 0, 0, 0]] * 3 + [[0, 0, 0.5, 0]]), "last row"),
])
def test_matrix_not_rigid(tmp_path, webxr_doc, change, why):
    doc = _with_matrices(copy.deepcopy(webxr_doc), (1,))
    entry = doc["frames"][1]["joints"]["middle-finger-phalanx-distal"]
    del entry["position"], entry["orientation"]
    m = np.array(entry["matrix"]).reshape(4, 4).T
    entry["matrix"] = change(m).T.ravel().tolist()
    _bad(tmp_path, doc, frame=1, time=1 / 90, joint="middle-finger-phalanx-distal",
         match=why)


@pytest.mark.parametrize("what", ["position", "orientation"])
def test_matrix_disagrees(tmp_path, webxr_doc, what):
    doc = _with_matrices(copy.deepcopy(webxr_doc), (3,))
    entry = doc["frames"][3]["joints"]["thumb-phalanx-proximal"]
    m = np.array(entry["matrix"]).reshape(4, 4).T
    if what == "position":
        m[0, 3] += 0.001
    else:
        m[:3, :3] = m[:3, :3] @ Rotation.from_rotvec([0.01, 0, 0]).as_matrix()
    entry["matrix"] = m.T.ravel().tolist()
    _bad(tmp_path, doc, frame=3, time=3 / 90, joint="thumb-phalanx-proximal",
         match=f"{what} and matrix disagree")


def test_non_unit_quaternion_beside_a_matrix(tmp_path, webxr_doc):
    doc = _with_matrices(copy.deepcopy(webxr_doc), (2,))
    entry = doc["frames"][2]["joints"]["wrist"]
    entry["orientation"] = [0.0, 0.0, 0.0, 0.0]
    _bad(tmp_path, doc, frame=2, joint="wrist", match="not a unit quaternion")
    entry["orientation"] = [float("nan"), 0.0, 0.0, 1.0]
    _bad(tmp_path, doc, frame=2, joint="wrist", match="NaN or infinity")


@pytest.mark.parametrize("t", [1 / 90, 0.5 / 90])
def test_times_go_backwards(tmp_path, webxr_doc, t):
    doc = copy.deepcopy(webxr_doc)
    doc["frames"][2]["time"] = t  # equal to frame 1's, or before it
    _bad(tmp_path, doc, frame=2, time=t, match="time goes backwards")


def test_missing_time_and_bad_types(tmp_path, webxr_doc):
    doc = copy.deepcopy(webxr_doc)
    del doc["frames"][1]["time"]
    _bad(tmp_path, doc, frame=1, match="'time' must be a finite number")
    doc = copy.deepcopy(webxr_doc)
    doc["frames"][1]["joints"]["wrist"]["position"] = [0, 0, "1"]
    _bad(tmp_path, doc, frame=1, joint="wrist", match="position must be 3 numbers")
    doc = copy.deepcopy(webxr_doc)
    doc["frames"][1]["joints"]["wrist"]["tracked"] = 0
    _bad(tmp_path, doc, frame=1, joint="wrist", match="'tracked' must be true or false")
    doc = copy.deepcopy(webxr_doc)
    del doc["frames"][1]["joints"]["wrist"]["orientation"]
    _bad(tmp_path, doc, frame=1, joint="wrist", match="no orientation")
    doc = copy.deepcopy(webxr_doc)
    doc["handedness"] = "none"
    _bad(tmp_path, doc, match="'handedness' must be 'left' or 'right'")
    doc["format"] = "leap-hand"
    _bad(tmp_path, doc, match="'format' must be one of")


def test_format_argument_must_match(tmp_path, webxr_doc):
    path = dump(tmp_path / "h.json", webxr_doc)
    with pytest.raises(TrackingError, match="format is webxr-hand, not mediapipe-hand"):
        read(path, "mediapipe-hand")
    with pytest.raises(TrackingError, match="holds a right hand, not a left one"):
        read(path, handedness="left")


# ---- CSV -------------------------------------------------------------------------------------

def _csv(tmp_path, text: str) -> str:
    path = tmp_path / "hand.csv"
    path.write_text(text)
    return str(path)


def test_csv_family_and_handedness_from_geometry(tmp_path):
    for family in ("webxr", "mediapipe"):
        seq = recording(family, 3)
        write(tmp_path / "r.csv", seq, "csv")
        assert read(tmp_path / "r.csv").handedness == "right"
        seq.positions = seq.positions * [-1.0, 1.0, 1.0]  # the mirror image: a left hand
        seq.orientations = None
        write(tmp_path / "l.csv", seq, "csv")
        back = read(tmp_path / "l.csv")
        assert back.family == family and back.handedness == "left"
        assert read(tmp_path / "l.csv", handedness="right").handedness == "right"


def test_csv_openxr_names(tmp_path):
    text = "time,joint,x,y,z\n" + "".join(
        f"0.0,{n},{k},0,0\n" for k, n in enumerate(["XR_HAND_JOINT_PALM_EXT", *WEBXR_JOINTS]))
    seq = read(_csv(tmp_path, text), handedness="left")
    assert seq.family == "openxr" and seq.positions[0, 3, 0] == 3.0


@pytest.mark.parametrize("text,match", [
    ("time,joint,x,y\n0,wrist,0,0\n", "no z column"),
    ("time,joint,x,y,z,qx\n", "no qy, qz, qw column"),
    ("time,joint,x,y,z,speed\n", "the header must name the columns"),
    ("time,joint,x,y,z\n", "no frames"),
    ("time,joint,x,y,z\n0,wrist,0,0\n", "line 2: 4 fields"),
    ("time,joint,x,y,z\n0,wrist,0,zero,0\n", "line 2: a value 'zero' is not a number"),
    ("time,joint,x,y,z\nnan,wrist,0,0,0\n", "time nan is not a finite number"),
])
def test_csv_bad_structure(tmp_path, text, match):
    path = _csv(tmp_path, text)
    with pytest.raises(TrackingError, match=match) as info:
        read(path)
    assert str(info.value).startswith(path) and "\n" not in str(info.value)


def test_csv_bad_rows_name_frame_and_joint(tmp_path):
    seq = recording("webxr", 3)
    write(tmp_path / "ok.csv", seq, "csv")
    lines = (tmp_path / "ok.csv").read_text().splitlines()
    t1 = float(seq.times[1])

    def bad(edit, **where):
        rows = list(lines)
        edit(rows)
        path = _csv(tmp_path, "\n".join(rows) + "\n")
        with pytest.raises(TrackingError) as info:
            read(path)
        msg = str(info.value)
        assert msg.startswith(path) and "\n" not in msg
        for k, v in where.items():
            assert v in msg, (k, msg)

    row = 1 + 25 + 9  # frame 1, index-finger-tip
    bad(lambda r: r.__setitem__(row, r[row].replace("index-finger-tip", "index-finger-nail")),
        frame="frame 1", time=f"time {t1:g} s", joint="joint index-finger-nail",
        why="unknown joint name")
    bad(lambda r: r.__setitem__(row, r[row].rsplit(",", 1)[0] + ",nan"),
        frame="frame 1", joint="joint index-finger-tip", why="NaN or infinity")
    bad(lambda r: r.__setitem__(row, ",".join(r[row].split(",")[:5] + ["0.5", "0", "0",
                                                                         "0.5"])),
        frame="frame 1", joint="joint index-finger-tip", why="not a unit quaternion")
    bad(lambda r: r.insert(row, r[row]), frame="frame 1", joint="joint index-finger-tip",
        why="appears twice")
    bad(lambda r: r.insert(len(r), r[1]), frame="frame 3", time="time 0 s",
        why="time goes backwards")


# ---- bounds ----------------------------------------------------------------------------------

def test_file_size_is_bounded_before_reading(tmp_path, webxr_doc, monkeypatch):
    path = dump(tmp_path / "big.json", webxr_doc)
    monkeypatch.setattr(bounds, "MAX_FILE_BYTES", os.path.getsize(path) - 1)
    with pytest.raises(TrackingError, match="more than the .* usdhand reads"):
        read(path)


def test_frame_and_row_counts_are_bounded(tmp_path, webxr_doc, monkeypatch):
    path = dump(tmp_path / "h.json", webxr_doc)
    monkeypatch.setattr(fields, "MAX_FRAMES", 4)
    with pytest.raises(TrackingError, match="5 frames, more than the 4"):
        read(path)
    write(tmp_path / "h.csv", recording("webxr", 5), "csv")
    monkeypatch.setattr(csvfile, "MAX_FRAMES", 4)
    with pytest.raises(TrackingError, match="more than 4 frames"):
        read(tmp_path / "h.csv")
    monkeypatch.setattr(csvfile, "MAX_ROWS", 100)
    with pytest.raises(TrackingError, match="more than 100 rows"):
        read(tmp_path / "h.csv")


def test_json_depth_duplicates_and_garbage(tmp_path, webxr_doc):
    deep = copy.deepcopy(webxr_doc)
    deep["extras"] = [[[[[[[[[1]]]]]]]]]
    _bad(tmp_path, deep, match="nested deeper than")
    path = tmp_path / "very-deep.json"
    path.write_text('{"format": "webxr-hand", "x": ' + "[" * 100_000 + "]" * 100_000 + "}")
    with pytest.raises(TrackingError, match="nested deeper than"):
        read(path)
    text = json.dumps(webxr_doc)
    path.write_text(text.replace('"handedness": "right"',
                                 '"handedness": "right", "handedness": "left"'))
    with pytest.raises(TrackingError, match="key 'handedness' appears twice"):
        read(path)
    path.write_text(text[:-10])
    with pytest.raises(TrackingError, match="not a JSON file"):
        read(path)
    path.write_bytes(b"{\xff\xfe}")
    with pytest.raises(TrackingError, match="not UTF-8"):
        read(path)


def test_long_values_are_cut_in_messages(tmp_path, webxr_doc):
    doc = copy.deepcopy(webxr_doc)
    doc["frames"][0]["joints"]["wrist"]["position"] = list(range(100_000))
    msg = _bad(tmp_path, doc, frame=0, joint="wrist", match="position must be 3 numbers")
    assert len(msg) < len(str(tmp_path)) + 200


def test_import_loads_no_pxr():
    code = ("import sys, usdhand.tracking\n"
            "print([m for m in sys.modules if m.split('.')[0] in ('pxr', 'numba')])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.stdout.strip() == "[]"


def test_fifo_and_missing_file(tmp_path):
    fifo = tmp_path / "hand.json"
    os.mkfifo(fifo)
    with pytest.raises(TrackingError, match="not a regular file"):
        read(fifo)  # returns at once: never blocks on the FIFO
    with pytest.raises(FileNotFoundError):
        read(tmp_path / "none.json")


# ---- any mutation: a sequence or one TrackingError line ------------------------------------

_JUNK = st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30),
                  st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
                  st.lists(st.floats(-2.0, 2.0), max_size=17),
                  st.dictionaries(st.text(max_size=6), st.integers(), max_size=3))


def _paths(value, prefix=()):
    """Every path (tuple of keys/indices) to a value inside a JSON document."""
    yield prefix
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _paths(v, prefix + (i,))


@pytest.mark.parametrize("family", ["openxr", "openxr matrices", "mediapipe"])
@given(data=st.data())
def test_mutated_files_give_a_sequence_or_one_line(tmp_path_factory, family, data):
    seq = recording(family.split()[0], 2)
    if family == "mediapipe":
        doc = mediapipe_document(seq)
    else:
        doc = webxr_document(seq, "openxr")
        if family.endswith("matrices"):
            doc = _with_matrices(doc)
    paths = list(_paths(doc))
    for _ in range(data.draw(st.integers(1, 3))):
        where = data.draw(st.sampled_from(paths[1:]))
        node = doc
        try:
            for k in where[:-1]:
                node = node[k]
            if data.draw(st.booleans()) and isinstance(node, dict):
                node.pop(where[-1], None)
            else:
                node[where[-1]] = data.draw(_JUNK)
        except (KeyError, IndexError, TypeError):
            continue  # an earlier mutation replaced a parent
    path = tmp_path_factory.mktemp("mutated") / "hand.json"
    path.write_text(json.dumps(doc))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            got = read(path)
        except TrackingError as exc:
            assert "\n" not in str(exc) and str(exc).startswith(str(path))
            return
    assert np.all(np.isfinite(got.positions)) and got.positions.shape[0] == len(got.times)
