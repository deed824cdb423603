"""Writing a file whole or not at all: a hidden temporary beside the output, renamed into
place (no pxr; the USD writers pass pxr's error type, :func:`usdhand.usd.stage.write_atomically`).
"""
from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from usdhand.errors import OutputError
from usdhand.fileio import interrupt
from usdhand.fileio.outputs import check_output_file, is_full, is_no_space, no_space_error

TEMP_MARK = ".tmp"
"""Temporary outputs are hidden files ``.<name>.<pid>.<random>.tmp<ext>`` beside the output
(while it writes a .usdc, USD itself writes ``<that name>.<random>`` and renames it)."""


def temp_prefix(output: str | os.PathLike) -> tuple[str, str]:
    """(prefix, suffix) of the temporary files written for ``output``, pid excluded."""
    out = Path(output)
    return f".{out.name}.", f"{TEMP_MARK}{out.suffix}"


def write_atomically(output: str | os.PathLike, write: Callable[[str], None],
                     failures: tuple[type[BaseException], ...] = (),
                     reason: Callable[[BaseException], str] = str) -> None:
    """Call ``write(tmp_path)`` for a temporary file beside ``output``, then rename it in place.

    An interrupted write (an exception, Ctrl-C, SIGTERM: the CLI turns it into
    KeyboardInterrupt) removes the temporary file and leaves the previous output, or none,
    never a partial file. So does a signal that arrived at any time before the rename, even
    one whose exception was swallowed (:mod:`usdhand.fileio.interrupt`). The output is checked to be
    a regular file (or absent) again right before the rename. A failed write becomes one
    :class:`~usdhand.errors.OutputError` naming the output (a full disk: its mount point,
    device and free space; usd-core's own error otherwise). A process killed outright
    (SIGKILL) cannot clean up: its hidden temporary file names its pid, is never at the
    output path, and is removed by the next write of the same output once that process is
    gone (:func:`remove_stale_temps`). An exception of a type in ``failures`` (a library's
    own error type, e.g. pxr's ``Tf.ErrorException``) also becomes an OutputError, its
    message ``reason(exc)``.
    """
    out = Path(output)
    folder = out.parent if str(out.parent) else Path(".")
    remove_stale_temps(out)
    prefix, suffix = temp_prefix(out)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f"{prefix}{os.getpid()}.", suffix=suffix,
                                   dir=folder)
    except OSError as exc:
        if is_no_space(exc):
            raise no_space_error(out) from None
        raise
    os.close(fd)
    try:
        try:
            write(tmp)
        except (OSError, OutputError, *failures) as exc:
            raise _write_error(out, tmp, exc, reason) from None
        os.chmod(tmp, _file_mode(out))
        with interrupt.committing():
            check_output_file(out)  # again: something may have been put there meanwhile
            os.replace(tmp, out)
        interrupt.note_written(str(out))
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _write_error(out: Path, tmp: str, exc: BaseException,
                 reason: Callable[[BaseException], str]) -> BaseException:
    """The one-line error for a failed ``write(tmp)`` of ``out`` (the unfinished temporary
    file removed: measured before, so the free space is the device's at the failure)."""
    try:
        written = os.path.getsize(tmp)
    except OSError:
        written = 0
    folder = out.parent if str(out.parent) else Path(".")
    if is_no_space(exc) or is_full(folder):
        err = no_space_error(out, written)
    elif isinstance(exc, (OSError, OutputError)):
        err = exc  # our own message already names the output; or a path/permission error
    else:
        err = OutputError(f"{out}: cannot write: {reason(exc)}")
    try:
        os.unlink(tmp)
    except OSError:
        pass
    return err


def remove_stale_temps(output: str | os.PathLike) -> list[Path]:
    """Delete temporary files of ``output`` left by processes that no longer run."""
    out = Path(output)
    folder = out.parent if str(out.parent) else Path(".")
    prefix, _ = temp_prefix(out)
    removed = []
    try:
        names = os.listdir(folder)
    except OSError:
        return removed
    for name in names:
        # ours end in .tmp<ext>; USD's own crate writer adds ".tmp.<random>" to that name
        if not (name.startswith(prefix) and f"{TEMP_MARK}." in name[len(prefix):]):
            continue
        pid = name[len(prefix):].split(".", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            try:
                os.unlink(folder / name)
                removed.append(folder / name)
            except OSError:
                pass
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _file_mode(path: Path) -> int:
    """The mode a new file would get (0666 less the umask), or the existing file's mode."""
    if path.exists():
        return path.stat().st_mode & 0o777
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask
