"""Reader of WebXR / OpenXR joint-pose JSON (``"format": "webxr-hand"`` or ``"openxr-hand"``).

Each frame holds ``time`` and ``joints``: a joint's pose is ``position`` + ``orientation``
(a unit quaternion x, y, z, w), or ``matrix`` (16 numbers, column-major, translation in
elements 12-14, as ``XRRigidTransform.matrix``), or both (they must agree); ``radius`` is
optional. A joint that is missing or carries ``"tracked": false`` was not tracked.
"""
from __future__ import annotations

import numpy as np

from usdhand.errors import TrackingError
from usdhand.tracking.bounds import located, shown
from usdhand.tracking.fields import (
    check_finite,
    frame_list,
    frame_time,
    handedness,
    is_number,
    vector,
)
from usdhand.tracking.fill import assemble
from usdhand.tracking.jointnames import FAMILY_JOINTS, canonical_name
from usdhand.tracking.poses import (
    bad_matrix,
    bad_quaternion,
    disagreement,
    matrix_quaternions,
    split_matrices,
)
from usdhand.tracking.sequence import HandSequence

FORMATS = {"webxr-hand": "webxr", "openxr-hand": "openxr"}
"""The ``format`` values this reader reads -> the joint family."""


def joint_index(path: str, family: str, name: object, where: str) -> int:
    """Index in ``family`` of the joint spelled ``name`` (any WebXR/OpenXR spelling)."""
    joints = FAMILY_JOINTS[family]
    canon = canonical_name(name) if isinstance(name, str) else None
    if canon is None or canon not in joints:
        hint = " (palm is an OpenXR joint: use \"format\": \"openxr-hand\")" \
            if canon == "palm" else ""
        raise TrackingError(f"{where}: unknown joint name {shown(name)} for "
                            f"{family}{hint}")
    return joints.index(canon)


def read_webxr(path: str, doc: dict, warn: bool = True) -> HandSequence:
    """The sequence in a parsed ``webxr-hand``/``openxr-hand`` document read from ``path``."""
    family = FORMATS[doc["format"]]
    joints = FAMILY_JOINTS[family]
    side = handedness(path, doc.get("handedness"))
    frames = frame_list(path, doc)
    nf, nj = len(frames), len(joints)
    times = np.empty(nf)
    pos = np.zeros((nf, nj, 3))
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (nf, nj, 1))
    mat = np.tile(np.eye(4).ravel(), (nf, nj, 1))
    radius = np.zeros((nf, nj))
    has = {k: np.zeros((nf, nj), dtype=bool)
           for k in ("tracked", "position", "orientation", "matrix", "radius")}
    previous = None
    for f, frame in enumerate(frames):
        t = times[f] = previous = frame_time(path, f, frame, previous)
        entries = frame.get("joints")
        if type(entries) is not dict:
            raise TrackingError(f"{located(path, f, t)}: 'joints' must be an object of "
                                f"joint poses, got {shown(entries)}")
        for name, entry in entries.items():
            where = located(path, f, t, name)
            j = joint_index(path, family, name, where)
            if type(entry) is not dict:
                raise TrackingError(f"{where}: a joint pose must be an object, got "
                                    f"{shown(entry)}")
            flag = entry.get("tracked", True)
            if type(flag) is not bool:
                raise TrackingError(f"{where}: 'tracked' must be true or false, got "
                                    f"{shown(flag)}")
            if not flag:
                continue
            has["tracked"][f, j] = True
            if "position" in entry:
                pos[f, j] = vector(entry["position"], 3, "position", where)
                has["position"][f, j] = True
            if "orientation" in entry:
                quat[f, j] = vector(entry["orientation"], 4, "orientation (x, y, z, w)", where)
                has["orientation"][f, j] = True
            if "matrix" in entry:
                mat[f, j] = vector(entry["matrix"], 16, "matrix", where)
                has["matrix"][f, j] = True
            if "radius" in entry:
                r = entry["radius"]
                if not is_number(r):
                    raise TrackingError(f"{where}: radius must be a number, got {shown(r)}")
                radius[f, j] = r
                has["radius"][f, j] = True
            if not has["matrix"][f, j] and not (has["position"][f, j]
                                                and has["orientation"][f, j]):
                missing = "orientation" if has["position"][f, j] else "position"
                raise TrackingError(f"{where}: no {missing}; a tracked joint's pose is "
                                    "'position' + 'orientation', or 'matrix'")
    tracked = has["tracked"]
    check_finite(path, times, joints, {"position": (pos, has["position"]),
                                       "orientation": (quat, has["orientation"])})
    _check_matrices(path, times, joints, pos, quat, mat, has)
    radii = None
    if has["radius"].any():
        gap = tracked & ~has["radius"]
        if gap.any():
            f, j = (int(i) for i in np.argwhere(gap)[0])
            raise TrackingError(f"{located(path, f, times[f], joints[j])}: no radius, while "
                                "other joints have one (give every tracked joint a radius "
                                "or none)")
        radii = radius
    return assemble(path, family, joints, side, times, tracked, pos, quat, radii, warn)


def _check_matrices(path: str, times: np.ndarray, joints: tuple[str, ...], pos: np.ndarray,
                    quat: np.ndarray, mat: np.ndarray, has: dict[str, np.ndarray]) -> None:
    """Matrices rigid, agreeing with the position and orientation given beside them; what a
    joint gives by its matrix alone (position, orientation or both) is taken from it (in
    place)."""
    m = has["matrix"]
    if not m.any():
        return
    at = np.argwhere(m)
    flat = mat[m]
    if not np.all(np.isfinite(flat)):
        k = int(np.flatnonzero(~np.isfinite(flat).all(axis=1))[0])
        f, j = at[k]
        raise TrackingError(f"{located(path, f, times[f], joints[j])}: matrix holds NaN or "
                            "infinity")
    k, why = bad_matrix(flat)
    if k >= 0:
        f, j = at[k]
        raise TrackingError(f"{located(path, f, times[f], joints[j])}: {why}")
    _, move, _ = split_matrices(flat)
    given_p, given_q = has["position"][m], has["orientation"][m]
    p = np.where(given_p[:, None], pos[m], move)
    q = np.where(given_q[:, None], quat[m], matrix_quaternions(flat))
    k, why = bad_quaternion(q)
    if k < 0:
        k, why = disagreement(p, q / np.linalg.norm(q, axis=1, keepdims=True), flat)
    if k >= 0:
        f, j = at[k]
        raise TrackingError(f"{located(path, f, times[f], joints[j])}: {why}")
    pos[m], quat[m] = p, q
