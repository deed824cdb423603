"""SIGINT and SIGTERM as a recorded fact, not only an exception.

The CLI installs :func:`install` as the first thing it does. A signal then raises
``KeyboardInterrupt`` (so atomic writes remove their temporary file) AND is recorded here,
because an exception raised at the wrong moment can be swallowed: pxr's module loader catches
whatever Python raises while it post-processes a module ("Error occurred postprocessing
module pxr.Vt._vt"), and the bake would go on. :func:`check` turns a recorded signal into
``KeyboardInterrupt`` again; the atomic writer calls it right before renaming an output
into place (inside :func:`committing`), so no output is replaced once a signal has arrived,
wherever it landed. No heavy imports here: this module must load before anything else.
"""
from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

SIGNALS = (signal.SIGINT, signal.SIGTERM)

_received: int | None = None
_active = False
_deferring = 0
_written: list[str] = []
_previous: dict[int, object] = {}


def _handler(signum: int, frame) -> None:
    global _received
    if _received is None:
        _received = signum
    if not _deferring:
        raise KeyboardInterrupt


def install() -> dict[int, object] | None:
    """Handle SIGINT and SIGTERM from now on (main thread only; elsewhere a no-op returning
    None); returns the previous handlers for :func:`restore`. Forgets earlier signals. A
    signal arriving while the handlers are being installed is recorded, not raised (the
    caller's :func:`check`, inside its ``try``, raises it), so none escapes the caller."""
    global _received, _active, _deferring, _previous
    if threading.current_thread() is not threading.main_thread():
        return None
    _received = None
    _written.clear()
    _deferring += 1
    try:
        _previous = {s: signal.signal(s, _handler) for s in SIGNALS}
        _active = True
    finally:
        _deferring -= 1
    return _previous


def restore(previous: dict[int, object] | None = None) -> None:
    """Put back the handlers :func:`install` replaced (``previous``, or the ones it saved),
    and forget the signal (library calls made later in the same process are not interrupted
    by it)."""
    global _active, _received
    if threading.current_thread() is not threading.main_thread():
        return
    previous = previous or (_previous if _active else None)
    if not previous:
        return
    for s, h in previous.items():
        signal.signal(s, h)
    _active, _received = False, None


def received() -> int | None:
    """The first signal received since :func:`install`, or None."""
    return _received


def check() -> None:
    """Raise ``KeyboardInterrupt`` if a signal was received (even if its exception was
    swallowed on the way)."""
    if _received is not None:
        raise KeyboardInterrupt


@contextmanager
def committing() -> Iterator[None]:
    """Around renaming an output into place: :func:`check` first, then a signal arriving
    inside the block is recorded but not raised until the block ends, so the rename happens
    entirely before it, or (checked first) not at all."""
    global _deferring
    _deferring += 1
    try:
        check()
        yield
    finally:
        _deferring -= 1
    check()


def note_written(path: str) -> None:
    """Record an output renamed into place (for the CLI's "interrupted" message)."""
    if _active:
        _written.append(path)


def written() -> list[str]:
    """Outputs renamed into place since :func:`install`."""
    return list(_written)


def forget_unhandled_mark() -> None:
    """Let a handled interrupt end the process with the exit code the CLI returns (130).

    CPython marks a KeyboardInterrupt that propagated out of ``exec()`` of a string as
    unhandled even when a caller catches it later (scipy's and pxr's import code run such
    strings, and the signal often lands there), and at exit it then kills the process by
    SIGINT instead (a subprocess sees -2; shells report that as 130 too). CPython 3.11
    keeps the mark in a global, cleared here; later versions keep it where this cannot
    reach, and the process still ends by SIGINT there.
    """
    import ctypes  # lazy: start-up time

    try:
        ctypes.c_int.in_dll(ctypes.pythonapi, "_Py_UnhandledKeyboardInterrupt").value = 0
    except (AttributeError, OSError, ValueError):
        pass
