"""Writing a hand sequence as ``webxr-hand`` / ``openxr-hand`` / ``mediapipe-hand`` JSON or as
CSV, in the shapes the readers read (numbers written exactly: a file round-trips).

Untracked joints are written as untracked: ``"tracked": false`` in WebXR/OpenXR JSON, a frame
without landmarks in MediaPipe JSON (its tracking is all or nothing), no row in CSV.
"""
from __future__ import annotations

import csv
import io
import json
import os

import numpy as np

from usdhand.errors import TrackingError
from usdhand.fileio.outputs import check_output_file
from usdhand.tracking.jointnames import FAMILY_JOINTS
from usdhand.tracking.sequence import HandSequence

FAMILY_FORMAT = {"webxr": "webxr-hand", "openxr": "openxr-hand", "mediapipe": "mediapipe-hand"}
"""The JSON format each family is written as by default."""


def _family_for(seq: HandSequence, format: str) -> str:
    """The family ``format`` writes ``seq`` as: its own, or WebXR for an OpenXR sequence
    (the ``palm`` joint dropped)."""
    if format == "csv":
        return seq.family
    wanted = {v: k for k, v in FAMILY_FORMAT.items()}.get(format)
    if wanted is None:
        raise TrackingError(f"unknown tracking format {format!r}; choose from "
                            f"{', '.join(FAMILY_FORMAT.values())}, csv")
    if wanted == seq.family or (wanted == "webxr" and seq.family == "openxr"):
        return wanted
    raise TrackingError(f"a {seq.family} sequence cannot be written as {format} (its joints "
                        "are another family's)")


def _columns(seq: HandSequence, family: str) -> np.ndarray:
    """Indices into ``seq.joints`` of the joints of ``family``."""
    return np.array([seq.joints.index(n) for n in FAMILY_JOINTS[family]])


def webxr_document(seq: HandSequence, family: str) -> dict:
    """The ``webxr-hand``/``openxr-hand`` JSON document of ``seq``."""
    if seq.orientations is None:
        raise TrackingError(f"{seq.source or 'hand sequence'}: WebXR/OpenXR joint poses need "
                            "orientations; this sequence has positions only (write csv)")
    cols = _columns(seq, family)
    names = FAMILY_JOINTS[family]
    frames = []
    for f, t in enumerate(seq.times.tolist()):
        joints = {}
        for name, j in zip(names, cols):
            if not seq.tracked[f, j]:
                joints[name] = {"tracked": False}
                continue
            entry = {"position": seq.positions[f, j].tolist(),
                     "orientation": seq.orientations[f, j].tolist()}
            if seq.radii is not None:
                entry["radius"] = float(seq.radii[f, j])
            joints[name] = entry
        frames.append({"time": t, "joints": joints})
    return {"format": FAMILY_FORMAT[family], "handedness": seq.handedness, "frames": frames}


def mediapipe_document(seq: HandSequence) -> dict:
    """The ``mediapipe-hand`` JSON document of ``seq`` (not mirrored)."""
    frames = []
    for f, t in enumerate(seq.times.tolist()):
        marks = []
        if seq.tracked[f].all():
            marks = [{"x": x, "y": y, "z": z} for x, y, z in seq.positions[f].tolist()]
        frames.append({"time": t, "hand_world_landmarks": marks,
                       "score": 1.0 if marks else 0.0})
    return {"format": "mediapipe-hand", "handedness": seq.handedness.capitalize(),
            "mirrored": False, "frames": frames}


def csv_text(seq: HandSequence) -> str:
    """The CSV of ``seq``: a header, then one row per tracked joint per frame."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    header = ["time", "joint", "x", "y", "z"]
    if seq.orientations is not None:
        header += ["qx", "qy", "qz", "qw"]
    if seq.radii is not None:
        header.append("radius")
    w.writerow(header)
    for f, t in enumerate(seq.times.tolist()):
        for j in np.flatnonzero(seq.tracked[f]):
            row = [repr(t), seq.joints[j], *map(repr, seq.positions[f, j].tolist())]
            if seq.orientations is not None:
                row += map(repr, seq.orientations[f, j].tolist())
            if seq.radii is not None:
                row.append(repr(float(seq.radii[f, j])))
            w.writerow(row)
    return out.getvalue()


def write(path: str | os.PathLike, seq: HandSequence, format: str | None = None) -> None:
    """Write ``seq`` to ``path`` as ``format`` (``webxr-hand``, ``openxr-hand``,
    ``mediapipe-hand`` or ``csv``; None: the sequence family's JSON format)."""
    format = format or FAMILY_FORMAT[seq.family]
    family = _family_for(seq, format)
    if format == "csv":
        text = csv_text(seq)
    elif family == "mediapipe":
        text = json.dumps(mediapipe_document(seq), allow_nan=False, separators=(",", ":"))
    else:
        text = json.dumps(webxr_document(seq, family), allow_nan=False,
                          separators=(",", ":"))
    out = check_output_file(path)
    with open(out, "w", encoding="utf-8", newline="") as fh:
        fh.write(text)
