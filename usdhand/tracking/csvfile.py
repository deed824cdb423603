"""Reader of hand-tracking CSV: one row per joint per frame,
``time,joint,x,y,z[,qx,qy,qz,qw][,radius]`` under a header row naming the columns.

The family is told by the joint names: ``0``-``20`` are MediaPipe landmarks, WebXR names are
WebXR joints, and ``palm`` or an OpenXR spelling (``XR_HAND_JOINT_..._EXT``,
``index_proximal``) make it OpenXR. Rows of one frame share its time; a frame starts where
the time grows. A CSV does not say which hand it holds: the caller says, or the joints'
geometry decides (:func:`~usdhand.tracking.chirality.geometric_side`).
"""
from __future__ import annotations

import csv
import io

import numpy as np

from usdhand.errors import TrackingError
from usdhand.tracking.bounds import MAX_FRAMES, MAX_ROWS, located, shown
from usdhand.tracking.chirality import geometric_side
from usdhand.tracking.fields import check_time
from usdhand.tracking.fill import assemble
from usdhand.tracking.jointnames import (
    FAMILY_JOINTS,
    MEDIAPIPE_JOINTS,
    canonical_name,
    is_openxr_spelling,
)
from usdhand.tracking.sequence import HandSequence

REQUIRED = ("time", "joint", "x", "y", "z")
QUATERNION = ("qx", "qy", "qz", "qw")
COLUMNS = (*REQUIRED, *QUATERNION, "radius")


def _header(path: str, row: list[str]) -> dict[str, int]:
    names = [c.strip().lower() for c in row]
    unknown = [c for c in names if c not in COLUMNS]
    if unknown or len(set(names)) != len(names):
        raise TrackingError(f"{path}: line 1: the header must name the columns "
                            f"{','.join(REQUIRED)}[,{','.join(QUATERNION)}][,radius]; got "
                            f"{shown(','.join(row))}")
    missing = [c for c in REQUIRED if c not in names]
    quat = [c for c in QUATERNION if c in names]
    if missing or len(quat) not in (0, 4):
        lack = missing or [c for c in QUATERNION if c not in names]
        raise TrackingError(f"{path}: line 1: the header has no {', '.join(lack)} column")
    return {c: names.index(c) for c in names}


def _family(names: set[str]) -> str:
    if all(n.strip() in MEDIAPIPE_JOINTS for n in names):
        return "mediapipe"
    return "openxr" if any(is_openxr_spelling(n) for n in names) else "webxr"


def _joint(family: str, name: str) -> int | None:
    if family == "mediapipe":
        name = name.strip()
        return MEDIAPIPE_JOINTS.index(name) if name in MEDIAPIPE_JOINTS else None
    canon = canonical_name(name)
    joints = FAMILY_JOINTS[family]
    return joints.index(canon) if canon in joints else None


def read_csv(path: str, text: str, handedness: str | None = None,
             warn: bool = True) -> HandSequence:
    """The sequence in the CSV ``text`` read from ``path``; ``handedness`` (``"left"`` /
    ``"right"``) says which hand it is, None: the joints' geometry decides."""
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        rows = [r for r in _bounded(path, reader) if any(c.strip() for c in r)]
    except csv.Error as exc:
        raise TrackingError(f"{path}: line {reader.line_num}: not CSV ({exc})") from None
    if not rows:
        raise TrackingError(f"{path}: empty CSV (no header row)")
    cols = _header(path, rows[0])
    body = rows[1:]
    if not body:
        raise TrackingError(f"{path}: no frames")
    family = _family({r[cols["joint"]] for r in body if len(r) == len(cols)})
    joints = FAMILY_JOINTS[family]
    if family == "mediapipe" and "qx" in cols:
        raise TrackingError(f"{path}: MediaPipe landmarks (joints 0-20) have no orientations; "
                            "the qx, qy, qz, qw columns belong to WebXR/OpenXR joints")
    value_cols = [cols[c] for c in ("x", "y", "z", *QUATERNION, "radius") if c in cols]
    times: list[float] = []
    frame_rows: list[int] = []
    joint_ids: list[int] = []
    values: list[list[float]] = []
    for line, row in enumerate(body, start=2):
        if len(row) != len(cols):
            raise TrackingError(f"{path}: line {line}: {len(row)} fields, the header names "
                                f"{len(cols)}")
        t = _number(path, line, row[cols["time"]], "time")
        if not np.isfinite(t):
            raise TrackingError(f"{located(path, len(times))}: line {line}: time {t} is not "
                                "a finite number of seconds")
        if not times or t != times[-1]:
            check_time(path, len(times), t, times[-1] if times else None)
            if len(times) == MAX_FRAMES:
                raise TrackingError(f"{path}: more than {MAX_FRAMES} frames, more than "
                                    "usdhand reads")
            times.append(t)
        f = len(times) - 1
        name = row[cols["joint"]]
        j = _joint(family, name)
        if j is None:
            raise TrackingError(f"{located(path, f, t, name)}: line {line}: unknown joint "
                                f"name for {family}")
        frame_rows.append(f)
        joint_ids.append(j)
        values.append([_number(path, line, row[c], "a value") for c in value_cols])
    nf, nj = len(times), len(joints)
    fi, ji = np.array(frame_rows), np.array(joint_ids)
    seen = np.zeros((nf, nj), dtype=np.int64)
    np.add.at(seen, (fi, ji), 1)
    twice = np.argwhere(seen > 1)
    if len(twice):
        f, j = (int(i) for i in twice[0])
        raise TrackingError(f"{located(path, f, times[f], joints[j])}: appears twice in the "
                            "frame")
    v = np.array(values, dtype=np.float64)
    tracked = seen == 1
    if family == "mediapipe":  # a frame with fewer than 21 landmarks has no tracking
        tracked &= tracked.all(axis=1, keepdims=True)
    pos = np.zeros((nf, nj, 3))
    pos[fi, ji] = v[:, :3]
    quat = radii = None
    if "qx" in cols:
        quat = np.tile([0.0, 0.0, 0.0, 1.0], (nf, nj, 1))
        quat[fi, ji] = v[:, 3:7]
    if "radius" in cols:
        radii = np.zeros((nf, nj))
        radii[fi, ji] = v[:, -1]
    t = np.array(times)
    seq = assemble(path, family, joints, handedness or "right", t, tracked, pos, quat, radii,
                   warn)
    if handedness is None:
        seq.handedness = geometric_side(family, seq.positions, seq.orientations)
    return seq


def _bounded(path: str, reader):
    for n, row in enumerate(reader):
        if n > MAX_ROWS:
            raise TrackingError(f"{path}: more than {MAX_ROWS} rows, more than usdhand reads")
        yield row


def _number(path: str, line: int, text: str, what: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise TrackingError(f"{path}: line {line}: {what} {shown(repr(text))} is not a number") \
            from None
