"""Opening stages with clear errors, carrying metadata over, and atomic writes."""
from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from pxr import Sdf, Tf, Usd, UsdGeom

USD_EXTENSIONS = (".usd", ".usda", ".usdc", ".usdz")


class UsdInputError(ValueError):
    """A USD input that cannot be used; the message names the file or prim."""


def open_stage(path: str | os.PathLike) -> Usd.Stage:
    """Open a stage read-only in spirit (never saved); errors name the file."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file")
    if not p.is_file():
        raise UsdInputError(f"{p}: not a file")
    try:
        stage = Usd.Stage.Open(str(p))
    except Tf.ErrorException as exc:
        first = str(exc).strip().splitlines()
        raise UsdInputError(f"{p}: cannot open as USD ({first[-1].strip() if first else exc})")
    if stage is None:
        raise UsdInputError(f"{p}: cannot open as USD")
    return stage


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
    """Refuse an output that is an input (or one of its layers) or sits in a missing or
    read-only folder."""
    out = Path(output)
    real = os.path.realpath(out)
    for i in inputs:
        if i and os.path.realpath(i) == real:
            raise UsdInputError(f"{out}: output path is an input; refusing to overwrite it")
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
    """Call ``write(tmp_path)`` for a temporary file beside ``output``, then rename it in place.

    An interrupted write leaves the previous output (or none), never a partial file.
    """
    out = Path(output)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.stem}.", suffix=out.suffix, dir=out.parent or ".")
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, _file_mode(out))
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _file_mode(path: Path) -> int:
    """The mode a new file would get (0666 less the umask), or the existing file's mode."""
    if path.exists():
        return path.stat().st_mode & 0o777
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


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
            raise OSError(f"{output}: could not write the layer")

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
