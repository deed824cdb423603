"""``usdhand info``: a rig summary and its validation.

The summary is a list of sections (:data:`SECTIONS`), each a small function
``(prim, rig | None) -> lines``; a section that needs the rig says so when the rig could not
be read. Every ``hand:`` attribute no section explains (e.g. the palm's and creases'
``hand:palm:*`` / ``hand:crease:*``) is listed by the last section with its type and length,
so new rig data shows up without touching this module; add a section for a nicer view.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pxr import Usd, UsdGeom

from usdhand.problems import ERROR, Problem
from usdhand.stages.registry import available
from usdhand.usd.poseio import pose_times
from usdhand.usd.rig_check import ATTRIBUTES, validate_and_read
from usdhand.usd.rigio import find_rigged_mesh
from usdhand.usd.stage import open_stage

Section = Callable[[Usd.Prim, object], list[str]]


def _range(times: list[float]) -> str:
    if not times:
        return "none"
    return f"{len(times)} samples, time {min(times):g} to {max(times):g}"


def mesh_section(prim, rig) -> list[str]:
    mesh = UsdGeom.Mesh(prim)
    pts = mesh.GetPointsAttr().Get() or []
    faces = mesh.GetFaceVertexCountsAttr().Get() or []
    stage = prim.GetStage()
    side = prim.GetAttribute("hand:side").Get()
    return [f"prim {prim.GetPath()}: {len(pts)} vertices, {len(faces)} faces, {side} hand",
            (f"units: metersPerUnit {UsdGeom.GetStageMetersPerUnit(stage):g}, upAxis "
             f"{UsdGeom.GetStageUpAxis(stage)}, hand:schemaVersion "
             f"{prim.GetAttribute('hand:schemaVersion').Get()}")]


def joints_section(prim, rig) -> list[str]:
    if rig is None:
        return ["(rig not readable)"]
    names = rig.joint_names
    lines = [f"{len(names)} joints"]
    children: dict[int, list[int]] = {}
    for i, p in enumerate(rig.parents):
        children.setdefault(int(p), []).append(i)
    for start in children.get(0, []):
        chain, j = [names[start]], start
        while len(children.get(j, [])) == 1:
            j = children[j][0]
            chain.append(names[j])
        lines.append(f"{names[0]} > " + " > ".join(chain))
    return lines


def dofs_section(prim, rig) -> list[str]:
    if rig is None:
        return ["(rig not readable)"]
    t = rig.dofs
    width = max(len(n) for n in t.names) if t.names else 0
    return [f"{len(t.names)} DOFs, limits in degrees"] + \
        [f"{n:<{width}}  [{lo:7.1f}, {hi:7.1f}]" for n, lo, hi in zip(t.names, t.lower, t.upper)]


def sweeps_section(prim, rig) -> list[str]:
    if rig is None:
        return ["(rig not readable)"]
    lines = [(f"{len(rig.sweeps)} sweeps ({rig.weight_method} weights); vertices bound = "
              "non-zero weight, main = weight >= 0.5")]
    for k, s in enumerate(rig.sweeps):
        w = rig.weights[:, k]
        runs = [[int(j), 1] for j in s.joints[:1]]
        for j in s.joints[1:]:
            if int(j) == runs[-1][0]:
                runs[-1][1] += 1
            else:
                runs.append([int(j), 1])
        keys = ", ".join(f"{rig.joint_names[j] if j >= 0 else 'forearm'}"
                         + (f" x{n}" if n > 1 else "") for j, n in runs)
        lines.append(f"{s.name}: {len(s.positions)} keys, {int(np.sum(w > 0))} vertices bound, "
                     f"{int(np.sum(w >= 0.5))} main; keys ride {keys}")
    return lines


def palm_section(prim, rig) -> list[str]:
    if rig is None:
        return ["(rig not readable)"]
    palm = rig.palm
    if palm is None:
        return ["(none: a version-1 rig, or the mesh had no palm skin to place the grid on)"]
    rows, cols = palm.grid_shape
    mps = sorted({rig.joint_names[j] for j in palm.changeable_joints})
    return [f"grid {rows} x {cols} interpolation points, {len(palm.changeable)} changeable "
            f"(bound to {', '.join(mps)}), degree {palm.surface.degree}",
            f"{len(palm.vertices)} palm vertices, {int(np.sum(palm.blend >= 1.0))} fully on the "
            f"surface, u in [{palm.uv[:, 0].min():.3g}, {palm.uv[:, 0].max():.3g}], "
            f"v in [{palm.uv[:, 1].min():.3g}, {palm.uv[:, 1].max():.3g}]"]


def creases_section(prim, rig) -> list[str]:
    if rig is None:
        return ["(rig not readable)"]
    c = rig.creases
    if c is None:
        return ["(none)"]
    lines = [f"source: {c.source or '(unknown)'}; {int(np.sum(c.vertex_depth > 0))} crease "
             f"vertices, deepest {c.vertex_depth.max(initial=0):.4g} stage units"]
    lines += [f"{x.name}: {len(x.points)} points, half-width {x.width:g} in (u, v), max depth "
              f"{x.depth:.4g}" for x in c.curves]
    return lines


def skin_section(prim, rig) -> list[str]:
    """The input's joint skin weights the lbs/dqs stages use (hand:skin:*), if stored."""
    if rig is None:
        return ["(rig not readable)"]
    if rig.skin_indices is None:
        return ["(none stored: the lbs and dqs stages derive joint weights from the sweep "
                "weights)"]
    used = np.unique(rig.skin_indices[rig.skin_weights > 0])
    return [f"hand:skin:jointIndices/jointWeights: {rig.skin_indices.shape[1]} influences "
            f"per vertex, {len(used)} joints used (the input's weights; lbs and dqs use "
            "them)"]


def deformers_section(prim, rig) -> list[str]:
    stack = prim.GetAttribute("hand:deformers").Get()
    return [f"stack: {', '.join(stack) if stack else '(none)'}",
            f"available: {', '.join(available())}"]


def frames_section(prim, rig) -> list[str]:
    stage = prim.GetStage()
    angles = prim.GetAttribute("hand:pose:angles")
    src = "hand:pose:angles" if angles and angles.GetNumTimeSamples() else "SkelAnimation"
    poses = pose_times(prim)
    baked = list(UsdGeom.Mesh(prim).GetPointsAttr().GetTimeSamples())
    stage_range = (f"{stage.GetStartTimeCode():g} to {stage.GetEndTimeCode():g} at "
                   f"{stage.GetTimeCodesPerSecond():g} fps") \
        if stage.HasAuthoredTimeCodeRange() else "not authored"
    return [f"stage: {stage_range}",
            f"poses ({src if poses else 'none'}): {_range(poses)}",
            f"baked points: {_range(baked)}"]


_KNOWN_PREFIXES = ("hand:pose:", "hand:palm:", "hand:crease:", "primvars:hand:palmBlend",
                   "primvars:hand:creaseDepth")


def other_attributes_section(prim, rig) -> list[str]:
    """Every hand: attribute (palm, creases, ...) that the sections above do not explain."""
    known = {a.name for a in ATTRIBUTES}
    lines = []
    for attr in prim.GetAttributes():
        name = attr.GetName()
        if not name.startswith(("hand:", "primvars:hand:")) or \
                name in known or name.startswith(_KNOWN_PREFIXES):
            continue
        value = attr.Get()
        size = f"{len(value)} values" if hasattr(value, "__len__") and \
            not isinstance(value, str) else repr(value)
        samples = attr.GetNumTimeSamples()
        lines.append(f"{name} ({attr.GetTypeName()}): {size}"
                     + (f", {samples} time samples" if samples else ""))
    return lines or ["(none)"]


SECTIONS: list[tuple[str, Section]] = [
    ("mesh", mesh_section), ("joints", joints_section), ("DOFs", dofs_section),
    ("sweeps", sweeps_section), ("palm", palm_section), ("creases", creases_section),
    ("skin weights", skin_section), ("deformers", deformers_section), ("frames", frames_section),
    ("other hand: data", other_attributes_section),
]
"""The summary, in order; append (title, function) to add a section."""


@dataclass
class RigInfo:
    prim: str
    sections: list[tuple[str, list[str]]] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not any(p.severity == ERROR for p in self.problems)

    def text(self) -> str:
        out = []
        for title, lines in self.sections:
            out.append(f"{title}:")
            out += [f"  {line}" for line in lines]
        n_err = sum(p.severity == ERROR for p in self.problems)
        n_warn = len(self.problems) - n_err
        out.append(f"validation: {'ok' if self.ok else 'FAILED'} ({n_err} errors, "
                   f"{n_warn} warnings)")
        out += [f"  {p.severity}: {p} [{p.rule}]" for p in self.problems]
        return "\n".join(out)


def rig_info(input_path: str, prim_path: str | None = None) -> RigInfo:
    """Summarize and validate the rigged mesh of ``input_path`` (see :data:`SECTIONS`)."""
    stage = open_stage(input_path)
    prim = find_rigged_mesh(stage, prim_path)
    problems, rig = validate_and_read(prim)
    info = RigInfo(str(prim.GetPath()), problems=problems)
    for title, section in SECTIONS:
        try:
            lines = section(prim, rig)
        except Exception as exc:  # noqa: BLE001 (a broken rig must still be summarized)
            lines = [f"(cannot summarize: {type(exc).__name__}: {exc})"]
        info.sections.append((title, lines))
    return info
