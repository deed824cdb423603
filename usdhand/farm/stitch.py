"""Putting a farm bake's clip layers together: the stitched clip set, or one flat layer.

The stitched output sublayers the topology layer (every prim and attribute spec of the
clips, without samples: :func:`UsdUtils.StitchClipsTopology`) and the input, as a plain bake
sublayers the input, and authors one clip set (``clips["default"]``) on the prim above the
mesh and its guides (or on each when they are top-level prims): the clip layers in frame
order, each active from its first frame, its times mapped one to one, and the manifest
(:func:`UsdUtils.StitchClipsManifest`) of the attributes the clips animate. USD interpolates
across a clip boundary from the two clips' samples, so between frames too the values are
the plain bake's. The topology and manifest layers are written beside the output first, the
output last, each by rename: once the output exists, everything it names is complete.
"""
from __future__ import annotations

import os
from pathlib import Path

from pxr import Sdf, UsdUtils, Vt

from usdhand.usd.bake import BakeOutput, BakeSource, stream_to_crate
from usdhand.usd.guides import guide_targets
from usdhand.usd.stage import export_layer, new_layer_over, write_atomically

CLIP_SET = "default"


def side_layers(output: str | os.PathLike) -> tuple[Path, Path]:
    """The topology and manifest layer files of a stitched ``output`` (UsdUtils' names)."""
    out = Path(output)
    return (out.with_name(UsdUtils.GenerateClipTopologyName(out.name)),
            out.with_name(UsdUtils.GenerateClipManifestName(out.name)))


def clip_prims(src: BakeSource) -> list[Sdf.Path]:
    """The prims the clip set goes on: the mesh's parent, which holds the guides too, or
    the mesh and its guides prim when the mesh is a top-level prim."""
    mesh = src.prim.GetPath()
    if mesh.GetParentPath() != Sdf.Path.absoluteRootPath:
        return [mesh.GetParentPath()]
    guides = {t.points.GetPrimPath() for t in guide_targets(src.stage, mesh, src.rig)}
    tops = {p.GetPrefixes()[0] for p in guides}
    return [mesh, *sorted(tops - {mesh})]


def _asset(path: Path, output: Path) -> str:
    """``path`` relative to the output's folder, as USD asset paths in the output are."""
    rel = os.path.relpath(os.path.realpath(path), os.path.dirname(os.path.realpath(output)))
    return rel if rel.startswith(".") else f"./{rel}"


def stitch(src: BakeSource, output: str | os.PathLike, clips: list[Path],
           starts: list[float]) -> None:
    """Write the clip set of ``clips`` (frame order; clip i from frame ``starts[i]``) at
    ``output``, with its topology and manifest layers beside it."""
    out = Path(output)
    topology_path, manifest_path = side_layers(out)
    files = [str(p) for p in clips]
    prims = clip_prims(src)

    def write_topology(tmp: str) -> None:  # UsdUtils saves the layers it stitches
        UsdUtils.StitchClipsTopology(_new_layer(tmp), files)

    def write_manifest(tmp: str) -> None:
        topology = Sdf.Layer.FindOrOpen(str(topology_path))
        manifest = _new_layer(tmp)
        for p in prims:  # each adds the attributes under its prim
            UsdUtils.StitchClipsManifest(manifest, topology, files, p)

    result = new_layer_over(src.stage, src.input_path)
    result.startTimeCode, result.endTimeCode = src.times[0], src.times[-1]
    result.subLayerPaths.insert(0, os.path.realpath(topology_path))
    ends = [Sdf.Layer.OpenAsAnonymous(f, True).endTimeCode for f in files]
    times = Vt.Vec2dArray([(t, t) for a, b in zip(starts, ends) for t in (a, b)])
    for p in prims:
        spec = Sdf.CreatePrimInLayer(result, p)
        spec.SetInfo("clips", {CLIP_SET: {
            "assetPaths": Sdf.AssetPathArray([_asset(c, out) for c in clips]),
            "primPath": str(p),
            "active": Vt.Vec2dArray([(t, i) for i, t in enumerate(starts)]),
            "times": times,
            "manifestAssetPath": Sdf.AssetPath(_asset(manifest_path, out)),
        }})
    write_atomically(topology_path, write_topology)
    write_atomically(manifest_path, write_manifest)
    export_layer(result, out)


def _new_layer(path: str) -> Sdf.Layer:
    """A new, empty layer file at ``path`` (a temporary: USD reads its format from the name)."""
    layer = Sdf.Layer.CreateNew(path)
    if layer is None:
        raise OSError(f"{path}: could not write the layer")
    return layer


def flatten(src: BakeSource, output: str | os.PathLike, clips: list[Path]) -> None:
    """Write every clip's samples into one plain layer at ``output``: the layer a plain bake
    writes (the same specs over the input, the same samples)."""
    template = BakeOutput(src).layer
    paths: list[Sdf.Path] = []
    first = Sdf.Layer.OpenAsAnonymous(str(clips[0]))

    def collect(path: Sdf.Path) -> None:
        if path.IsPropertyPath() and first.ListTimeSamplesForPath(path):
            paths.append(path)

    first.Traverse(Sdf.Path.absoluteRootPath, collect)

    def write_frames(target: Sdf.Layer, flush) -> None:
        for clip in clips:  # one clip open at a time: memory stays one clip's
            layer = Sdf.Layer.OpenAsAnonymous(str(clip))
            with Sdf.ChangeBlock():
                for path in paths:
                    for t in layer.ListTimeSamplesForPath(path):
                        target.SetTimeSample(path, t, layer.QueryTimeSample(path, t))
            flush()

    if Path(output).suffix.lower() in (".usdc", ".usd"):
        stream_to_crate(template, str(output), write_frames)
    else:
        write_frames(template, lambda: None)
        export_layer(template, output)
