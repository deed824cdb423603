"""Confined, bounded reading of the files an input names (pure Python: no pxr, no numpy).

An input file (a glTF, a USD layer) may name other files: glTF buffer URIs, USD sublayers and
references. A hostile input could name ``/etc/passwd``, ``../../secret``, ``/dev/zero`` or a
FIFO and have usdhand read it (into its output, into an error message) or block forever.
The rule: a path found inside an input resolves only to a **regular file inside
the input's own folder tree**, after percent-decoding and symlink resolution.

:func:`resolve_inside` applies the rule without opening anything (``os.path.realpath`` and
``os.stat`` only, so a FIFO or a device is refused before any ``open`` could block on it);
:func:`read_regular` then reads a file with ``O_NOFOLLOW | O_NONBLOCK``, checks again on the
open descriptor that it is a regular file, and reads at most the expected size plus one byte,
so a file that grows, shrinks or is swapped meanwhile is an error, never an unbounded read.

Extra trusted folders (a studio's asset library that inputs reference by absolute path) can be
listed in the environment variable ``USDHAND_ASSET_ROOTS`` (``os.pathsep``-separated); paths
inside them are accepted as if they were inside the input's folder.
"""
from __future__ import annotations

import os
import re
import stat
import urllib.parse
from pathlib import Path

from usdhand.errors import UsdhandError
from usdhand.fileio.outputs import file_kind

__all__ = ["ConfinementError", "ROOTS_ENV", "read_regular", "resolve_inside",
           "trusted_roots"]

ROOTS_ENV = "USDHAND_ASSET_ROOTS"
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]*:")
_DRIVE = re.compile(r"^[A-Za-z]:")


class ConfinementError(UsdhandError):
    """A path named inside an input that usdhand refuses to read (the message says why)."""


class MissingFile(ConfinementError):
    """The path is allowed but names no file."""


def trusted_roots() -> list[str]:
    """The real paths of the folders listed in ``USDHAND_ASSET_ROOTS`` (absolute ones only)."""
    value = os.environ.get(ROOTS_ENV, "")
    return [os.path.realpath(p) for p in value.split(os.pathsep) if p and os.path.isabs(p)]


def _shown(path: str) -> str:
    """A path for a one-line message: as it is when printable, else its repr."""
    return path if path.isprintable() else repr(path)


def _inside(path: str, root: str) -> bool:
    return path == root or path.startswith(root.rstrip(os.sep) + os.sep)


_PSEUDO = ("/proc", "/sys", "/dev")


def resolve_inside(base_dir: str | os.PathLike, reference: str, what: str, *,
                   decode: bool = True, allow_absolute: bool = False,
                   root: str | os.PathLike | None = None, confine: bool = True) -> Path:
    """The real path of the regular file ``reference`` names, relative to ``base_dir``.

    ``reference`` is a relative URI (``decode``: percent-decoded first, as glTF URIs are) or a
    file path. ``what`` names the input, the field and the reference (e.g.
    ``"hand.gltf: buffers[0] uri 'a.bin'"``) and starts every message. Refused with a
    :class:`ConfinementError`: a URI scheme (``file:``, ``http:``, ...; ``data:`` URIs are the
    caller's business), a drive letter, a NUL byte or a backslash, an absolute path (unless
    ``allow_absolute``), with ``confine`` a real path (symlinks resolved) outside ``root``'s
    real folder tree (default ``base_dir``) and the folders of :func:`trusted_roots`, a path
    in ``/proc``, ``/sys`` or ``/dev``, a missing file and anything that is not a regular
    file (folders, FIFOs, devices, sockets). Nothing is opened: only ``lstat``/``stat``.
    """
    ref = str(reference)
    if not ref.strip():
        raise ConfinementError(f"{what} is empty")
    if _SCHEME.match(ref) and not _DRIVE.match(ref):
        scheme = ref.split(":", 1)[0]
        raise ConfinementError(f"{what}: {scheme}: URIs are not read (only files)")
    try:
        name = urllib.parse.unquote(ref, errors="strict") if decode else ref
    except UnicodeDecodeError:
        raise ConfinementError(f"{what} is not valid percent-encoded UTF-8") from None
    if "\0" in name:
        raise ConfinementError(f"{what} holds a NUL byte")
    if decode and ("\\" in name or _DRIVE.match(name)):
        raise ConfinementError(f"{what} is not a relative path with '/' separators")
    base = os.path.realpath(base_dir)
    top = base if root is None else os.path.realpath(root)
    if os.path.isabs(name) and not allow_absolute:
        raise ConfinementError(f"{what} is an absolute path; only files inside the input's "
                               f"folder {_shown(top)} are read")
    real = os.path.realpath(os.path.join(base, name))
    if confine and not any(_inside(real, r) for r in [top, *trusted_roots()]):
        raise ConfinementError(f"{what} resolves to {_shown(real)}, outside the input's "
                               f"folder {_shown(top)}; only files inside it are read")
    if any(_inside(real, r) for r in _PSEUDO):
        raise ConfinementError(f"{what} resolves to {_shown(real)}, a system file, not a "
                               "data file")
    try:
        mode = os.stat(real).st_mode
    except FileNotFoundError:
        raise MissingFile(f"{what} not found ({_shown(real)})") from None
    except OSError as exc:
        raise ConfinementError(f"{what} cannot be read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(mode):
        raise ConfinementError(f"{what} is {file_kind(mode)}, not a regular file")
    return Path(real)


def read_regular(path: str | os.PathLike, what: str, size: int | None = None,
                 limit: int | None = None) -> bytes:
    """The bytes of the regular file ``path``: exactly ``size`` bytes when given (a file of
    another size is an error), else the whole file if it is at most ``limit`` bytes.

    Opened with ``O_NONBLOCK`` (a FIFO or a device swapped in never blocks the open) and
    ``O_NOFOLLOW`` (a last-component symlink swapped in is refused); the open descriptor is
    checked to be a regular file before anything is read, and at most the expected size plus
    one byte is read. Errors are :class:`ConfinementError` starting with ``what``.
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOFOLLOW", 0) \
        | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    try:  # symlinks resolved first: O_NOFOLLOW then only refuses one swapped in meanwhile
        fd = os.open(os.path.realpath(path), flags)
    except OSError as exc:
        raise ConfinementError(f"{what}: cannot read ({exc.strerror or exc})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ConfinementError(f"{what} is {file_kind(info.st_mode)}, not a regular file")
        expected = size if size is not None else info.st_size
        if size is not None and info.st_size != size:
            raise ConfinementError(f"{what} has {info.st_size} bytes, but {size} are "
                                   "declared")
        if limit is not None and expected > limit:
            raise ConfinementError(f"{what} has {expected} bytes, more than the {limit} "
                                   "usdhand reads")
        os.set_blocking(fd, True)
        chunks, left = [], expected + 1
        while left > 0:
            chunk = os.read(fd, min(left, 1 << 24))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
    except OSError as exc:
        raise ConfinementError(f"{what}: cannot read ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if len(data) != expected:
        raise ConfinementError(f"{what} changed while it was read ({len(data)} bytes "
                               f"read, {expected} expected)")
    return data
