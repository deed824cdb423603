"""usd-core's raw stderr output, turned into one-line usdhand warnings (or dropped).

usd-core writes to the process's stderr on its own: TF diagnostics
("Warning: in _ReportErrors at line 3326 of .../stage.cpp -- Sublayer hierarchy with root
layer ... has cycles ...", from C++ and from worker threads), ``fprintf`` lines
("failed call to posix_madvise(...)") and Python errors it prints itself while reading a
damaged file ("TypeError: No to_python (by-value) converter found for C++ type: ...").
The CLI runs each verb inside :func:`filtered_stderr`: file descriptor 2 becomes a file
read by a thread, and ``sys.stderr`` a stream that filters the same way, so

* a TF warning or error becomes one ``usdhand: warning: usd-core: <what>`` line (each
  distinct text once, the "(instantiating stage on stage ...)" tail and the ``@`` quotes
  dropped); the errors usdhand reports itself are already one error line;
* the known noise lines (posix_madvise, no to_python converter, the
  PXR_WORK_THREAD_LIMIT banner) are dropped;
* once a signal has been received (:mod:`usdhand.fileio.interrupt`), only usdhand's own lines
  pass (a signal landing in pxr's module loader makes it print tracebacks);
* everything else passes unchanged, as it comes: a line is held back only while it could
  still turn out to be one of the above (progress lines, which end in no newline, are not).

Standard library only: nothing here imports pxr.
"""
from __future__ import annotations

import codecs
import contextlib
import io
import os
import re
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from usdhand.fileio import interrupt

_TF_CODES = ("Warning", "Runtime Error", "Coding Error", "Fatal Error", "Error", "Status")
_TF_PREFIXES = tuple(f"{c}{t}: " for c in _TF_CODES for t in ("", " (secondary thread)"))
_TF_LINE = re.compile(r"^(?P<code>[A-Za-z ]+?)(?: \(secondary thread\))?: "
                      r"(?:in \S+ at line \d+ of \S+ -- )?(?P<text>.*)$")
_NOISE = ("failed call to posix_madvise",
          "TypeError: No to_python (by-value) converter found for C++ type",
          "Error occurred postprocessing module",
          "##########",
          "#  PXR_WORK_THREAD_LIMIT is overridden")
_OURS = "usdhand"
_TAIL = re.compile(r"\s*\(instantiating stage on stage @[^@]*@ <0x[0-9a-f]+>\)\s*$")


def usd_line(line: str) -> str | None:
    """The usdhand warning for one line usd-core wrote (without its newline), "" to drop
    it, or None when it is not usd-core's."""
    if line.startswith(_NOISE):
        return ""
    if line.startswith(_TF_PREFIXES):
        m = _TF_LINE.match(line)
        if m and m.group("code") in _TF_CODES:
            if m.group("code") == "Status":
                return ""
            text = re.sub(r"@([^@\s]+)@", r"\1", _TAIL.sub("", m.group("text")))
            return f"usdhand: warning: usd-core: {' '.join(text.split())}"
    return None


def _could_become(partial: str) -> bool:
    """True while an unfinished line might still turn out to be usd-core's (hold it)."""
    return any(p.startswith(partial) or partial.startswith(p)
               for p in (*_NOISE, *_TF_PREFIXES))


def _continues(line: str) -> bool:
    """True for what follows a multi-line diagnostic (a traceback it quotes, a blank)."""
    return not line or line.startswith((" ", "\t", "Traceback", "KeyboardInterrupt", "^"))


class LineFilter:
    """Feed text as it is written; :meth:`feed` passes through what is not usd-core's,
    converted or dropped what is (see the module docstring). One per stream."""

    def __init__(self, out: Callable[[str], None], seen: set[str]) -> None:
        self._out, self._seen = out, seen
        self._held = ""        # the start of a line not yet decided
        self._passing = False  # the current line was decided to pass: the rest follows
        self._continuing = False  # inside a converted diagnostic's continuation lines

    def feed(self, text: str) -> None:
        while text:
            line, nl, text = text.partition("\n")
            if self._passing:
                self._emit(line + nl)
                self._passing = not nl
                continue
            self._held += line
            if nl:
                self._finish(self._held)
                self._held = ""
            elif not self._hold(self._held):
                self._passing = True
                self._emit(self._held)
                self._held = ""

    def _hold(self, partial: str) -> bool:
        if interrupt.received() is not None or _could_become(partial):
            return True
        if self._continuing and _continues(partial):
            return True
        self._continuing = False
        return False

    def _finish(self, line: str) -> None:
        """A whole line (no newline)."""
        if interrupt.received() is not None:
            if line.startswith(_OURS):
                self._emit(line + "\n")
            return
        if self._continuing and _continues(line):
            return  # a multi-line diagnostic's rest (e.g. a traceback it quotes)
        self._continuing = False
        verdict = usd_line(line)
        if verdict is None:
            self._emit(line + "\n")
        elif verdict:
            self._continuing = True
            if verdict not in self._seen:
                self._seen.add(verdict)
                self._emit(verdict + "\n")
        else:
            self._continuing = line.startswith(_NOISE[:3])

    def _emit(self, text: str) -> None:
        if text:
            self._out(text)

    def close(self) -> None:
        """End of input: an unfinished line is decided as it stands."""
        if self._held:
            held, self._held = self._held, ""
            if interrupt.received() is None and usd_line(held) is None:
                self._emit(held)


class _FilteringStream(io.TextIOBase):
    """``sys.stderr`` while a verb runs: writes go through a :class:`LineFilter` to the
    real stream; ``isatty``/``fileno`` are the real stream's (progress output checks
    isatty)."""

    def __init__(self, target, lock: threading.Lock, seen: set[str]) -> None:
        self._target, self._lock, self._pid = target, lock, os.getpid()
        self._filter = LineFilter(self._write_target, seen)

    def _locked(self):
        """The lock shared with the reader thread; in a forked child (the bake's deforming
        process) there is no reader, and the copied lock may have been held at the fork."""
        return self._lock if os.getpid() == self._pid else contextlib.nullcontext()

    def _write_target(self, text: str) -> None:
        self._target.write(text)
        self._target.flush()

    def write(self, text: str) -> int:
        with self._locked():
            self._filter.feed(text)
        return len(text)

    def flush(self) -> None:
        self._target.flush()

    def isatty(self) -> bool:
        return self._target.isatty()

    def fileno(self) -> int:
        return self._target.fileno()

    @property
    def encoding(self) -> str:
        return getattr(self._target, "encoding", "utf-8")

    @property
    def buffer(self):
        """The real stream's bytes (unfiltered: nothing of usd-core's goes through it)."""
        return self._target.buffer

    def finish(self) -> None:
        with self._locked():
            self._filter.close()


def _fd_target(fd: int):
    """A text stream on ``fd`` (a duplicate of the real stderr), line-buffered."""
    return open(fd, "w", encoding=getattr(sys.__stderr__, "encoding", None) or "utf-8",
                errors="backslashreplace", buffering=1, closefd=False)


POLL = 0.05
"""Seconds between two reads of what C++ wrote (its lines show with this delay at most)."""


@contextmanager
def filtered_stderr() -> Iterator[None]:
    """Run the block with usd-core's raw stderr filtered (module docstring): both what C++
    writes to file descriptor 2 and what Python writes to ``sys.stderr``.

    File descriptor 2 becomes an unlinked temporary file, not a pipe: a write to it never
    blocks (a pipe that fills while a pxr call holds the GIL would deadlock against the
    Python thread that empties it). A thread reads it every :data:`POLL` seconds."""
    seen: set[str] = set()
    lock = threading.Lock()
    original = sys.stderr
    if not hasattr(os, "pread"):  # the reader needs it (POSIX)
        yield
        return
    try:
        real_fd = os.dup(2)
        capture = tempfile.TemporaryFile()
    except OSError:  # no stderr, or no room for the capture: nothing filtered
        yield
        return
    try:
        uses_fd2 = original is not None and original.fileno() == 2
    except (AttributeError, OSError, ValueError):  # a test's capture, a StringIO
        uses_fd2 = False
    if original is not None:
        original.flush()
    target = _fd_target(real_fd) if uses_fd2 or original is None else original
    stream = _FilteringStream(target, lock, seen)
    os.dup2(capture.fileno(), 2)
    stop = threading.Event()
    reader = threading.Thread(target=_pump, args=(capture.fileno(), stop, target, lock, seen),
                              daemon=True, name="usdhand-stderr")
    reader.start()
    sys.stderr = stream
    try:
        yield
    finally:
        sys.stderr = original
        stream.finish()
        os.dup2(real_fd, 2)
        stop.set()
        reader.join()
        if target is not original:
            target.flush()
        os.close(real_fd)
        capture.close()


def _pump(fd: int, stop: threading.Event, target, lock: threading.Lock,
          seen: set[str]) -> None:
    """The reader thread: what C++ writes to fd 2 (a file), filtered, to the real stderr,
    until ``stop`` is set and all of it is read."""
    def out(text: str) -> None:
        target.write(text)
        target.flush()

    filt = LineFilter(out, seen)
    decode = codecs.getincrementaldecoder("utf-8")(errors="backslashreplace").decode
    offset = 0
    while True:
        last = stop.is_set()
        while chunk := os.pread(fd, 65536, offset):
            offset += len(chunk)
            with lock:
                filt.feed(decode(chunk))
        if last:
            break
        stop.wait(POLL)
    with lock:
        filt.feed(decode(b"", final=True))
        filt.close()


def terminal_progress(label: str) -> Callable[[int, int], None] | None:
    """A progress printer for stderr when it is a terminal, else None."""
    if not sys.stderr.isatty():
        return None

    def show(done: int, total: int) -> None:
        sys.stderr.write(f"\r{label}: {done}/{total} frames")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return show
