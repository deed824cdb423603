"""Output paths: regular files only, and one clear line when the disk is full.

Pure standard library (no pxr): the USD writer (:func:`usdhand.usd.stage.write_atomically`),
the image writers and the CLI all use it.
"""
from __future__ import annotations

import errno
import os
import stat
from collections.abc import Callable
from pathlib import Path

from usdhand.errors import OutputError

_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))


def file_kind(mode: int) -> str:
    """The kind of a non-regular file from its ``st_mode``, for messages ("a FIFO", ...)."""
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def _existing(path: str | os.PathLike, fits: Callable[[int], bool], noun: str,
              needed: str) -> Path:
    """``path``, or OutputError when it exists and its mode does not ``fits`` (a symlink is
    judged by what it points to; a dangling one is fine: it is replaced)."""
    out = Path(path)
    try:
        mode = os.stat(out).st_mode
    except FileNotFoundError:
        return out
    except OSError as exc:
        raise OutputError(f"{out}: cannot use as {noun} ({exc.strerror})") from None
    if not fits(mode):
        raise OutputError(f"{out}: exists and is {file_kind(mode)}, {needed}")
    return out


def check_output_file(path: str | os.PathLike) -> Path:
    """Refuse an output path that exists and is not a regular file (a device such as
    /dev/null, a FIFO, a socket, a folder): renaming a new file over it would replace it."""
    return _existing(path, stat.S_ISREG, "an output", "not a regular file; outputs are "
                     "written as regular files only")


def check_output_folder(path: str | os.PathLike) -> Path:
    """Refuse an output folder path that exists and is not a folder."""
    return _existing(path, stat.S_ISDIR, "an output folder", "not a folder")


NO_SPACE = (errno.ENOSPC, errno.EDQUOT)
NO_SPACE_TEXT = (os.strerror(errno.ENOSPC), os.strerror(errno.EDQUOT))
"""How a full disk shows in an error's text ("No space left on device", "Disk quota
exceeded"), for writers that report it only as text (usd-core, OpenImageIO)."""


def is_no_space(exc: BaseException) -> bool:
    """True when ``exc`` says the disk (or the user's quota) is full."""
    if isinstance(exc, OSError) and exc.errno in NO_SPACE:
        return True
    text = " ".join(str(a) for a in getattr(exc, "args", ())) or str(exc)
    return any(t in text for t in NO_SPACE_TEXT)


def size_text(n: float) -> str:
    """Bytes as 1,234 B / 12.3 KiB / 4.5 MiB / 6.7 GiB."""
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{int(n):,} B"


def mount_of(folder: str | os.PathLike) -> tuple[str, str]:
    """(mount point, "type source major:minor") of the filesystem holding ``folder``, read from
    /proc/self/mountinfo (the longest mount point above the folder on its device); the
    device number alone where there is no mountinfo."""
    real = os.path.realpath(folder)
    dev = os.stat(real).st_dev
    number = f"{os.major(dev)}:{os.minor(dev)}"
    best = ("", f"device {number}")
    try:
        with open("/proc/self/mountinfo", encoding="utf-8", errors="replace") as f:
            lines = f.read().splitlines()
    except OSError:
        return real, best[1]
    for line in lines:
        left, _, right = line.partition(" - ")
        fields, tail = left.split(), right.split()
        if len(fields) < 5 or len(tail) < 2 or fields[2] != number:
            continue
        point = fields[4].replace("\\040", " ")
        inside = real == point or real.startswith(point.rstrip("/") + "/")
        if inside and len(point) > len(best[0]):
            kind = tail[0] if tail[1] in (tail[0], "none") else f"{tail[0]} {tail[1]}"
            best = (point, f"{kind}, device {number}")
    return best[0] or real, best[1]


def free_space(folder: str | os.PathLike) -> tuple[int, int]:
    """(bytes free to an unprivileged user, total bytes) of the filesystem holding
    ``folder``."""
    vfs = os.statvfs(folder)
    return vfs.f_bavail * vfs.f_frsize, vfs.f_blocks * vfs.f_frsize


FULL = 64 * 1024
"""A write that failed with less than this free on its device (and less than 5% of it)
failed for want of space, whatever the writer's message says (OpenEXR says only "File
output failed")."""


def is_full(folder: str | os.PathLike) -> bool:
    """True when the filesystem holding ``folder`` is (almost) full."""
    try:
        free, total = free_space(folder)
    except OSError:
        return False
    return free < min(FULL, 0.05 * total)


def no_space_error(output: str | os.PathLike, written: int = 0) -> OutputError:
    """The one-line error for an output that filled its disk, measured before its unfinished
    temporary file (``written`` bytes) is removed: the output, the mount point and device,
    the space free without the output, and how far the output got."""
    out = Path(output)
    folder = out.parent if str(out.parent) else Path(".")
    try:
        point, device = mount_of(folder)
        free, total = free_space(folder)
        room = f"{size_text(free + written)} free of {size_text(total)} without this output"
    except OSError:
        point, device, room = str(folder), "device unknown", "free space unknown"
    got = f", which had reached {size_text(written)} (removed)" if written else \
        " (nothing written)"
    return OutputError(f"{out}: no space left on device {point} ({device}): {room}{got}")
