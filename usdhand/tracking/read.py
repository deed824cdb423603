"""Reading any hand-tracking file: JSON by its ``"format"``, anything else as CSV."""
from __future__ import annotations

import os

from usdhand.errors import TrackingError
from usdhand.tracking.bounds import load_json, read_bytes, shown
from usdhand.tracking.csvfile import read_csv
from usdhand.tracking.mediapipe import FORMAT as MEDIAPIPE_FORMAT
from usdhand.tracking.mediapipe import SCORE_THRESHOLD, read_mediapipe
from usdhand.tracking.sequence import HandSequence
from usdhand.tracking.webxr import FORMATS as WEBXR_FORMATS
from usdhand.tracking.webxr import read_webxr

FORMATS: tuple[str, ...] = (*WEBXR_FORMATS, MEDIAPIPE_FORMAT, "csv")
"""The file formats read (and written): the JSON ``"format"`` values, and ``csv``."""


def read(path: str | os.PathLike, format: str | None = None, *,
         handedness: str | None = None, score_threshold: float = SCORE_THRESHOLD,
         warn: bool = True) -> HandSequence:
    """The hand sequence in the tracking file ``path``.

    ``format`` (one of :data:`FORMATS`) says what the file must be; None: a file starting
    with ``{`` is JSON of the format its ``"format"`` names, anything else CSV. A CSV does not
    say which hand it holds: ``handedness`` does, else the joints' geometry; a JSON file says
    (``handedness`` must then agree). ``score_threshold``: MediaPipe frames scored below it
    have no tracking. ``warn``: one warning when untracked joints were filled. Every problem
    with the file is a :class:`~usdhand.errors.TrackingError` naming the file, the frame
    (index and time) and the joint.
    """
    if format is not None and format not in FORMATS:
        raise TrackingError(f"unknown tracking format {shown(format)}; choose from "
                            f"{', '.join(FORMATS)}")
    if handedness is not None and handedness not in ("left", "right"):
        raise TrackingError(f"handedness must be 'left' or 'right', got {shown(handedness)}")
    where = str(path)
    data = read_bytes(path)
    is_json = data.lstrip(b"\xef\xbb\xbf \t\r\n")[:1] == b"{"
    if format == "csv" or (format is None and not is_json):
        try:
            text = data.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise TrackingError(f"{where}: not UTF-8 text ({exc.reason} at byte "
                                f"{exc.start})") from None
        return read_csv(where, text, handedness, warn)
    doc = load_json(where, data)
    kind = doc.get("format")
    if kind not in FORMATS or kind == "csv":
        raise TrackingError(f"{where}: 'format' must be one of "
                            f"{', '.join(f for f in FORMATS if f != 'csv')}; got {shown(kind)}")
    if format is not None and kind != format:
        raise TrackingError(f"{where}: the file's format is {kind}, not {format}")
    if kind == MEDIAPIPE_FORMAT:
        seq = read_mediapipe(where, doc, score_threshold, warn)
    else:
        seq = read_webxr(where, doc, warn)
    if handedness is not None and handedness != seq.handedness:
        raise TrackingError(f"{where}: the file holds a {seq.handedness} hand, not a "
                            f"{handedness} one")
    return seq
