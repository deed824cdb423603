"""Opening stages with clear errors, carrying metadata over, and atomic writes."""
from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from pxr import Ar, Sdf, Tf, Usd, UsdGeom

from usdhand.ahead import fork_frozen
from usdhand.errors import OutputError, UsdhandError
from usdhand.fileio import atomic, interrupt
from usdhand.fileio.outputs import check_output_file
from usdhand.io.confine import ConfinementError, MissingFile, resolve_inside, trusted_roots

USD_EXTENSIONS = (".usd", ".usda", ".usdc", ".usdz")


class UsdInputError(UsdhandError):
    """A USD input that cannot be used; the message names the file or prim."""


def usd_reason(exc: BaseException) -> str:
    """The human part of a pxr error (each Tf error's commentary), safe against messages that
    quote invalid UTF-8 from a damaged file."""
    parts = []
    for err in getattr(exc, "args", ()) or (exc,):
        try:
            parts.append(str(getattr(err, "commentary", err)))
        except UnicodeDecodeError:
            parts.append("the file holds bytes that are not valid UTF-8 text")
    return " ".join("; ".join(parts).split())


CRATE_MAGIC = b"PXR-USDC"
PROBE_TIMEOUT = 5.0
"""Seconds the probe child may read for, plus one per :data:`PROBE_READ_RATE` bytes of the
files given (a damaged file that makes the reader loop is refused after this, however it is
damaged; docs/performance.md has the probe's times)."""
PROBE_READ_RATE = 10e6
"""Bytes per second of crate file the probe's time allows for beyond :data:`PROBE_TIMEOUT`."""
PROBE_WALL_FACTOR = 6.0
"""The probe's time is CPU time (RLIMIT_CPU in the child: a loaded machine, or a tracer,
does not make a healthy file look damaged); the wall clock waits this many times longer,
for a child that is starved rather than looping."""
PROBE_SPAWN_START = 10.0
"""Seconds more for a spawned probe (no fork): a fresh interpreter importing pxr, slower on a
loaded machine."""
PROBE_MEMORY = 2 * 2**30
"""Bytes of new data the probe child may allocate (plus 16 x the files' size): a corrupted
count that would make the reader allocate terabytes fails at once in the child instead of
filling the machine's memory (setrlimit RLIMIT_DATA)."""


@dataclass(frozen=True)
class Unreadable:
    """A probe status: the child could not read the crate file ``path`` (``reason``)."""

    path: str
    reason: str


def _read_stage(path: str) -> Usd.Stage | None:
    """Open one crate layer, then the stage on it (with its sublayers), and read every
    attribute's default value and time samples (a damaged value would otherwise first be
    read, and crash or allocate, in the parent). Errors of the crate layer itself and of
    reading values are
    raised; a stage that does not compose (a sublayer missing) is None, for the parent to
    report by name."""
    layer = Sdf.Layer.FindOrOpen(path)
    if layer is None:
        raise ValueError("cannot open as USD")
    try:
        stage = Usd.Stage.Open(layer)
    except Tf.ErrorException:
        return None
    if stage is not None:
        for prim in stage.Traverse():
            for attr in prim.GetAttributes():
                attr.Get()
                for t in attr.GetTimeSamples():
                    attr.Get(t)
    return stage


def _read_everything(paths: list[str]) -> Iterator[tuple[str, str | None]]:
    """What the probe does: read each stage of ``paths`` (:func:`_read_stage`) and, as a
    stage of its own, every crate layer of its layer stack (what opening that sublayer alone
    reads), yielding (real path, None) for each crate file once it has been read, or
    (real path, reason) for one that cannot be read (it is damaged). A file whose layers name
    a file :func:`check_layer_assets` refuses is passed over without composing it, and so is
    a stage that does not compose (the parent then reports them)."""
    pending, done = [os.path.realpath(p) for p in paths], set()
    while pending:
        path = pending.pop(0)
        if path in done:
            continue
        done.add(path)
        try:  # what composing would open, checked before anything composes
            layer = Sdf.Layer.FindOrOpen(path)
        except (Tf.ErrorException, ValueError, MemoryError) as exc:
            yield path, _unreadable_reason(exc)
            continue
        if layer is None:
            continue
        try:
            check_layer_assets(Path(path), layer, os.environ.get(_INPUT_DIR_ENV) or
                               os.path.dirname(path), Sdf.Layer.FindOrOpen)
        except (Tf.ErrorException, UsdInputError):
            continue
        try:
            stage = _read_stage(path)
        except (Tf.ErrorException, ValueError, MemoryError) as exc:
            yield path, _unreadable_reason(exc)
            continue
        if stage is None:
            continue
        pending += [lay.realPath for lay in stage.GetLayerStack(includeSessionLayers=False)
                    if lay.realPath and lay.realPath not in done and is_crate(lay.realPath)]
        yield path, None


def _unreadable_reason(exc: BaseException) -> str:
    """The reason a crate file could not be read, for the one-line error."""
    reason = "out of memory" if isinstance(exc, MemoryError) else usd_reason(exc)
    if isinstance(exc, MemoryError) or "bad_alloc" in reason:
        reason += " (a corrupted count asks for more memory than the file can hold)"
    return reason


def is_crate(path: str | os.PathLike) -> bool:
    """True for a binary .usdc crate file (by its magic bytes, whatever its extension)."""
    try:
        with open(path, "rb") as f:
            return f.read(len(CRATE_MAGIC)) == CRATE_MAGIC
    except OSError:
        return False


def probe_crate_files(shown: Path, paths: list[str]) -> set[str]:
    """Open the crate files ``paths`` (and their sublayers) in a child process first; return
    the real paths of the crate files it read (``paths`` and every crate layer below them).

    usd-core's binary reader can crash the process (SIGSEGV) on a damaged .usdc, which no
    exception handler sees (the fuzz run found such files: the crash came while composing
    the stage), loop for minutes, or allocate what a corrupted count asks for. The child
    (:func:`_read_everything`) opens each stage, with its sublayers, and reads every
    attribute's default value and time samples, with its new memory bounded
    (:data:`PROBE_MEMORY`) and its time too (:func:`probe_timeout`); if it dies by a
    signal, runs out of time or cannot read a crate file, that becomes a one-line error
    naming ``shown``, and this process never opens the file. One child reads all the files;
    it is a fork where the platform has one (no start-up: the cost is the reading itself),
    else a fresh interpreter. Text layers are opened in-process directly.
    """
    import signal  # lazy: start-up time

    if not paths:
        return set()
    # build USD's schema registry (lazily built, once) here, where every later use needs it:
    # in the forked child it would be built anew, at copy-on-write cost
    Usd.SchemaRegistry()
    status, read = _probe_forked(paths) if hasattr(os, "fork") else _probe_spawned(paths)
    if status == "timeout" or status == signal.SIGXCPU:
        raise UsdInputError(f"{shown}: reading it did not finish in "
                            f"{round(probe_timeout(paths), 1):g} s (a damaged .usdc?)")
    if isinstance(status, Unreadable):
        if os.path.realpath(shown) == status.path:  # worded as when this process opens it
            raise UsdInputError(f"{shown}: cannot open as USD: {status.reason}")
        raise UsdInputError(f"{shown}: sublayer {status.path} cannot be opened: "
                            f"{status.reason}")
    if status:
        raise UsdInputError(f"{shown}: corrupted USD file: usd-core's reader crashed on it "
                            f"({signal.Signals(status).name})")
    return read


def probe_timeout(paths: list[str]) -> float:
    """Seconds the probe of ``paths`` may take: :data:`PROBE_TIMEOUT` plus their reading at
    :data:`PROBE_READ_RATE`."""
    return PROBE_TIMEOUT + _size(paths) / PROBE_READ_RATE


def _size(paths: list[str]) -> int:
    total = 0
    for p in paths:
        try:
            total += os.path.getsize(p)
        except OSError:
            pass
    return total


def _bound_child(paths: list[str]) -> None:
    """In the probe child: default signal handling (a signal ends it, as a crash the parent
    reports; the parent's handlers would turn SIGTERM into KeyboardInterrupt here), at most
    :func:`probe_timeout` seconds of CPU (RLIMIT_CPU), and at
    most :data:`PROBE_MEMORY` (+ 16 x the files' size) of new data (RLIMIT_DATA, on top of
    what it inherited), so a corrupted count fails at once as an allocation error."""
    import resource  # lazy: start-up time
    import signal  # lazy: start-up time

    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    cpu = math.ceil(probe_timeout(paths))
    try:  # its time: SIGXCPU once it has computed this long
        resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu + 1))
    except (ValueError, OSError):
        pass
    try:
        with open("/proc/self/status") as f:
            data = next(int(line.split()[1]) * 1024 for line in f if line.startswith("VmData:"))
    except (OSError, StopIteration, ValueError):
        return
    limit = data + PROBE_MEMORY + 16 * _size(paths)
    try:
        soft, hard = resource.getrlimit(resource.RLIMIT_DATA)
        if hard != resource.RLIM_INFINITY:
            limit = min(limit, hard)
        if soft == resource.RLIM_INFINITY or soft > limit:
            resource.setrlimit(resource.RLIMIT_DATA, (limit, hard))
    except (ValueError, OSError):
        pass


def _report(path: str, reason: str | None) -> bytes:
    """One record of the probe's report: the path, or ``!path\treason`` for a failure."""
    return os.fsencode(path if reason is None else f"!{path}\t{reason}") + b"\0"


def _parse_reports(data: bytes) -> tuple[Unreadable | None, set[str]]:
    """(the first unreadable file or None, the files read) from the probe's report."""
    read, failed = set(), None
    for rec in data.split(b"\0"):
        if not rec:
            continue
        text = os.fsdecode(rec)
        if text.startswith("!"):
            path, _, reason = text[1:].partition("\t")
            failed = failed or Unreadable(path, reason)
        else:
            read.add(text)
    return failed, read


def _probe_forked(paths: list[str]) -> tuple[int | str | Unreadable | None, set[str]]:
    """Run the probe in a forked child: (the signal that killed it, "timeout", an
    :class:`Unreadable` or None; the files it read, reported through a pipe,
    NUL-separated)."""
    r, w = os.pipe()
    pid = fork_frozen()
    if pid == 0:  # the child: read, say nothing, and leave without running any cleanup
        try:
            import faulthandler  # lazy: start-up time

            os.close(r)
            faulthandler.disable()  # a crash here is the expected report, not a bug
            _bound_child(paths)
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
            os.dup2(devnull, 2)
            for path, reason in _read_everything(paths):
                os.write(w, _report(path, reason))
        finally:
            os._exit(0)
    os.close(w)
    try:
        reports = _wait_reading(pid, r, probe_timeout(paths) * PROBE_WALL_FACTOR)
    except BaseException:  # Ctrl-C while waiting: leave no child behind
        os.kill(pid, 9)
        os.waitpid(pid, 0)
        raise
    finally:
        os.close(r)
    if reports is None:
        os.kill(pid, 9)
        os.waitpid(pid, 0)
        return "timeout", set()
    _, status = os.waitpid(pid, 0)
    failed, read = _parse_reports(reports)
    signum = os.WTERMSIG(status) if os.WIFSIGNALED(status) else None
    return signum or failed, read


def _wait_reading(pid: int, r: int, timeout: float) -> bytes | None:
    """What the child ``pid`` writes to the pipe ``r`` until it ends, or None if it runs
    past ``timeout`` seconds. Returns as soon as the child ends: at the pipe's end of file
    (the child holds its only write end) or, where Linux has pidfds, when the child's pidfd
    becomes readable (even if some other process inherited the write end)."""
    import select  # lazy: start-up time
    import time  # lazy: start-up time

    deadline = time.monotonic() + timeout
    try:
        pidfd = os.pidfd_open(pid)
    except (AttributeError, OSError):
        pidfd = None
    chunks = []
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            ready = select.select([r] if pidfd is None else [r, pidfd], [], [], left)[0]
            if r in ready:
                data = os.read(r, 65536)
                if not data:
                    return b"".join(chunks)
                chunks.append(data)
            elif ready:  # the child ended: all it wrote is in the pipe
                os.set_blocking(r, False)
                try:
                    while data := os.read(r, 65536):
                        chunks.append(data)
                except BlockingIOError:
                    pass
                return b"".join(chunks)
    finally:
        if pidfd is not None:
            os.close(pidfd)


def _probe_spawned(paths: list[str]) -> tuple[int | str | Unreadable | None, set[str]]:
    """Run the probe in a fresh interpreter (where there is no fork), bounded alike."""
    import subprocess  # lazy: start-up time
    import sys  # lazy: start-up time

    code = ("import os, sys\nfrom usdhand.usd.stage import _bound_child, _read_everything, "
            "_report\n_bound_child(sys.argv[1:])\n"
            "for p, why in _read_everything(sys.argv[1:]):\n"
            "    os.write(1, _report(p, why))\n")
    try:
        proc = subprocess.run([sys.executable, "-c", code, *paths], capture_output=True,
                              timeout=probe_timeout(paths) * PROBE_WALL_FACTOR + PROBE_SPAWN_START,
                              check=False,
                              env=dict(os.environ))
    except subprocess.TimeoutExpired:
        return "timeout", set()
    failed, read = _parse_reports(proc.stdout)
    return (-proc.returncode if proc.returncode < 0 else failed), read


def open_stage(path: str | os.PathLike) -> Usd.Stage:
    """Open a stage read-only in spirit (never saved); errors name the file, or the sublayer
    that is missing or unreadable (checked first, so USD prints no warnings of its own)."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file")
    if not p.is_file():
        raise UsdInputError(f"{p}: not a file")
    if not os.access(p, os.R_OK):
        raise UsdInputError(f"{p}: not readable (permission denied)")
    if p.suffix.lower() in (".glb", ".gltf"):
        raise UsdInputError(f"{p}: a glTF file, not USD; run `usdhand rig` on it first")
    read = set()  # crate files a probe has read
    # the probe child checks the asset paths against the input's folder (strict mode) too
    previous = os.environ.get(_INPUT_DIR_ENV)
    os.environ[_INPUT_DIR_ENV] = os.path.realpath(p.parent)
    try:
        if is_crate(p) and Sdf.Layer.Find(str(p)) is None:
            read = probe_crate_files(p, [str(p)])  # it and every crate layer below it
        root = Sdf.Layer.FindOrOpen(str(p))
        if root is None:
            raise UsdInputError(f"{p}: cannot open as USD (not a USD file?)")
        layers = _check_sublayers(p, root, read)
        stage = Usd.Stage.Open(root)
        del layers  # held open until the stage holds them
    except Tf.ErrorException as exc:
        raise UsdInputError(f"{p}: cannot open as USD: {usd_reason(exc)}") from None
    finally:
        if previous is None:
            os.environ.pop(_INPUT_DIR_ENV, None)
        else:
            os.environ[_INPUT_DIR_ENV] = previous
    if stage is None:
        raise UsdInputError(f"{p}: cannot open as USD")
    return stage


_INPUT_DIR_ENV = "_USDHAND_INPUT_DIR"
"""Set while :func:`open_stage` runs: the input's folder, for the probe child's checks."""


def layer_assets(layer: Sdf.Layer) -> list[tuple[str, str]]:
    """(kind, asset path) of every file composing ``layer`` makes USD open: its sublayers,
    the references and payloads of its prims (in variants too) and its value clips (their
    asset paths and manifests). Read from the layer's specs, without composing anything."""
    refs = [("sublayer", str(sub)) for sub in layer.subLayerPaths]

    def visit(path: Sdf.Path) -> None:
        if not (path.IsPrimPath() or path.IsPrimVariantSelectionPath()):
            return
        spec = layer.GetPrimAtPath(path)
        if spec is None:
            return
        for kind, items in (("reference", spec.referenceList.GetAddedOrExplicitItems()),
                            ("payload", spec.payloadList.GetAddedOrExplicitItems())):
            refs.extend((f"{kind} of {path}", item.assetPath) for item in items
                        if item.assetPath)
        clips = spec.GetInfo("clips") if spec.HasInfo("clips") else {}
        for name, clip_set in (clips.items() if isinstance(clips, dict) else ()):
            if not isinstance(clip_set, dict):
                continue
            for asset in clip_set.get("assetPaths", ()):
                refs.append((f"value clip {name} of {path}", asset.path))
            manifest = clip_set.get("manifestAssetPath")
            if manifest is not None and manifest.path:
                refs.append((f"clip manifest {name} of {path}", manifest.path))

    layer.Traverse(layer.pseudoRoot.path, visit)
    return [(k, a) for k, a in refs if a]


def check_asset(shown: Path, layer: Sdf.Layer, kind: str, asset: str, input_dir: str,
                is_root: bool) -> str | None:
    """The absolute path of the file ``asset`` (found in ``layer``) names, once
    :func:`usdhand.io.confine.resolve_inside` accepts it: a regular file (never a FIFO, a
    device or a folder, which could block or never end), no URI scheme, nothing in /proc,
    /sys or /dev; and, when ``USDHAND_ASSET_ROOTS`` is set (strict mode), inside the input's
    folder tree ``input_dir`` or one of those folders. Raises UsdInputError naming ``shown``.
    None for a missing reference, payload or clip: USD composes without it, as it does, and
    its warning becomes one usdhand warning line (a missing sublayer is an error)."""
    anchored = layer.ComputeAbsolutePath(asset)
    outer = Ar.SplitPackageRelativePathOuter(anchored)[0] \
        if Ar.IsPackageRelativePath(anchored) else anchored
    where = "" if is_root else f" (in {layer.identifier})"
    try:
        resolve_inside("/", outer, f"{shown}: {kind} {asset}{where}", decode=False,
                       allow_absolute=True, root=input_dir, confine=bool(trusted_roots()))
    except ConfinementError as exc:
        if isinstance(exc, MissingFile) and kind != "sublayer":
            return None
        raise UsdInputError(str(exc)) from None
    return anchored


def check_layer_assets(shown: Path, root: Sdf.Layer, input_dir: str,
                       open_layer: Callable[[str], Sdf.Layer | None],
                       before_open: Callable[[list[str]], None] | None = None
                       ) -> list[Sdf.Layer]:
    """Check every file composing ``root`` would open (:func:`layer_assets`,
    :func:`check_asset`), layer by layer, opening each layer only once the path naming it
    passed; ``before_open(paths)`` runs on each depth's new paths first (the crate probe).
    Returns the layers opened (keep them alive until the stage holds them)."""
    seen = {root.identifier}
    depth, opened = [root], []
    while depth:
        found = [(layer, kind, asset, anchored) for layer in depth
                 for kind, asset in layer_assets(layer)
                 if (anchored := check_asset(shown, layer, kind, asset, input_dir,
                                             layer is root)) is not None]
        if before_open is not None:
            before_open(list(dict.fromkeys(a for *_, a in found)))
        depth = []
        for layer, kind, asset, anchored in found:
            try:
                child = open_layer(anchored)
            except Tf.ErrorException as exc:
                raise UsdInputError(f"{shown}: {kind} {asset} cannot be opened: "
                                    f"{usd_reason(exc)}") from None
            if child is None:
                raise UsdInputError(f"{shown}: {kind} {asset} (of {layer.identifier}) "
                                    "not found")
            if child.identifier not in seen:
                seen.add(child.identifier)
                depth.append(child)
                opened.append(child)
    return opened


def _check_sublayers(path: Path, root: Sdf.Layer, read: set[str]) -> list[Sdf.Layer]:
    """Every file ``root`` composes (sublayers, references, payloads, clips; recursively)
    passes :func:`check_asset` and opens, or a UsdInputError names it.

    Layers are opened depth by depth; crate files neither in memory nor already ``read`` by
    a probe are probed before they are opened, all of one depth in one child (a crate root's
    probe has read every crate layer of its layer stack)."""

    def probe(paths: list[str]) -> None:
        unread = [r for r in paths if is_crate(r) and Sdf.Layer.Find(r) is None
                  and os.path.realpath(r) not in read]
        read.update(probe_crate_files(path, unread))

    return check_layer_assets(path, root, os.path.realpath(path.parent),
                              Sdf.Layer.FindOrOpen, probe)


def copy_stage_metadata(src: Usd.Stage, layer: Sdf.Layer) -> None:
    """Carry up axis, units, default prim and the time range over to a new root layer."""
    names = [lay.defaultPrim for lay in src.GetLayerStack() if lay.defaultPrim]
    if names:
        layer.defaultPrim = names[0]
    pseudo = layer.pseudoRoot
    pseudo.SetInfo(UsdGeom.Tokens.upAxis, UsdGeom.GetStageUpAxis(src))
    pseudo.SetInfo(UsdGeom.Tokens.metersPerUnit, UsdGeom.GetStageMetersPerUnit(src))
    if src.HasAuthoredTimeCodeRange():
        layer.startTimeCode = src.GetStartTimeCode()
        layer.endTimeCode = src.GetEndTimeCode()
    layer.timeCodesPerSecond = src.GetTimeCodesPerSecond()
    layer.framesPerSecond = src.GetFramesPerSecond()


def check_output_path(output: str | os.PathLike, inputs: list[str]) -> Path:
    """Refuse an output that is an input (or one of its layers), is not a regular file
    (a device, a FIFO, a folder: :func:`~usdhand.fileio.outputs.check_output_file`) or sits in a
    missing or read-only folder. Called before any work, so also where a signal that
    arrived during start-up stops the verb (:func:`usdhand.fileio.interrupt.check`)."""
    interrupt.check()
    out = Path(output)
    real = os.path.realpath(out)
    for i in inputs:
        if i and os.path.realpath(i) == real:
            raise UsdInputError(f"{out}: output path is an input; refusing to overwrite it")
    check_output_file(out)
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise UsdInputError(f"{out}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise UsdInputError(f"{out}: folder {folder} is not writable")
    return out


def layer_paths(stage: Usd.Stage) -> list[str]:
    """Real paths of every file layer the stage uses (to keep outputs off them)."""
    return [layer.realPath for layer in stage.GetUsedLayers() if layer.realPath]


def write_atomically(output: str | os.PathLike, write: Callable[[str], None]) -> None:
    """:func:`usdhand.fileio.atomic.write_atomically` for USD writers: a pxr error raised by
    ``write`` becomes one :class:`~usdhand.errors.OutputError` naming the output."""
    atomic.write_atomically(output, write, (Tf.ErrorException,), usd_reason)


def export_layer(layer: Sdf.Layer, output: str | os.PathLike) -> None:
    """Atomically export an (anonymous) layer to ``output`` in the format of its extension
    (.usd is written as usdc), with its sublayer paths made relative to the output."""
    # rewrite a copy: a stage open on ``layer`` would recompose against the new paths
    final = Sdf.Layer.CreateAnonymous(Path(output).suffix)
    final.TransferContent(layer)
    relative_sublayers(final, output)

    def write(tmp: str) -> None:
        args = {"format": "usdc"} if Path(output).suffix == ".usd" else {}
        if not final.Export(tmp, args=args):
            raise OutputError(f"{output}: could not write the layer")

    write_atomically(output, write)


def new_layer_over(src: Usd.Stage, input_path: str | os.PathLike) -> Sdf.Layer:
    """An anonymous layer that sublayers ``input_path`` (absolute while we author, so the
    stage composes) and carries the input stage's metadata; see :func:`export_layer`."""
    layer = Sdf.Layer.CreateAnonymous(".usda")
    copy_stage_metadata(src, layer)
    layer.subLayerPaths.append(os.path.realpath(input_path))
    return layer


def relative_sublayers(layer: Sdf.Layer, output: str | os.PathLike) -> None:
    """Rewrite absolute sublayer paths relative to the output's folder (portable files)."""
    folder = os.path.dirname(os.path.realpath(output))
    paths = list(layer.subLayerPaths)
    for i, p in enumerate(paths):
        if os.path.isabs(p):
            rel = os.path.relpath(p, folder)
            paths[i] = rel if rel.startswith(".") else f"./{rel}"
    layer.subLayerPaths[:] = paths
