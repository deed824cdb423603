"""The quality report (``usdhand quality``): how well deformer stacks keep a hand's
shape, in figures, one row per stack and pose (no pxr; the input is read by
:mod:`usdhand.usd.quality`).

Per row, against the rest mesh:

- ``volume_change``: % change of the enclosed volume of the welded mesh (seam duplicates
  merged; ``None`` when the welded mesh is not closed);
- ``same_mm`` / ``fold_mm`` / ``contact_mm`` / ``pairs``: total length of the curves where
  the surface crosses itself (exact triangle-triangle segments,
  :mod:`usdhand.geometry.intersect`), split by the bones of the two triangles
  (:mod:`usdhand.rig.bones`: the input's skin weights when the rig has them, else the
  sweeps; ``bones`` names which): *same* when both triangles belong to one bone (its skin
  buckling into itself), *fold* when the bones are the same or adjacent (``same_mm``
  included: skin folding into itself at a bent joint; both the deformer's fault), *contact*
  otherwise (a fingertip pressing into the palm: the pose's); ``pairs`` is the number of
  intersecting triangle pairs (``fold_pairs`` + ``contact_pairs``, ``same_pairs`` among the
  fold ones);
- ``edge_min`` / ``edge_median`` / ``edge_max``: posed / rest edge lengths;
- ``segments``: % volume change of every bone's piece of skin, closed by caps over its
  borders (:class:`usdhand.geometry.measure.PartVolumes`); the table shows the worst,
  :func:`format_bones` all of them;
- ``palm``: :func:`usdhand.rig.palm.palm_collapse` (thickness ratio, crumple = 1st percentile
  of the palm edge ratios, flipped palm triangles) when the rig has a palm surface.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from usdhand.deformers.stack import DeformerStack
from usdhand.errors import UsdhandError
from usdhand.geometry.intersect import self_intersections
from usdhand.geometry.measure import PartVolumes, edge_ratios, welded_mesh
from usdhand.rig.bones import BONES, pair_kinds, sweep_vertex_bones, triangle_bones, vertex_bones
from usdhand.rig.palm import palm_collapse
from usdhand.rig.pose import angles_from_mapping, random_angles
from usdhand.rig.presets import FIST, GRASP, OPEN, POINT
from usdhand.stages import registry

POSES: dict[str, dict[str, float]] = {"rest": {}, "open": OPEN, "fist": FIST,
                                      "grasp": GRASP, "point": POINT}
"""Poses the report measures: the rest pose and the presets' targets (usdhand.rig.presets;
``count`` and ``wave`` are animations, not poses); besides, ``random<seed>`` is a pose drawn
uniformly within the rig's limits (:func:`usdhand.rig.pose.random_angles`)."""
RANDOM = "random"
DEFAULT_POSES = ("rest", "fist", "grasp")
BASELINES = ("lbs", "dqs")
"""Single-stage stacks added to the default set when they are registered."""


@dataclass
class QualityRow:
    """The figures of one deformer stack at one pose (see the module docstring)."""

    stack: str
    pose: str
    bones: str
    volume_change: float | None
    same_mm: float
    fold_mm: float
    contact_mm: float
    pairs: int
    same_pairs: int
    fold_pairs: int
    contact_pairs: int
    edge_min: float
    edge_median: float
    edge_max: float
    segments: dict[str, float]
    palm: dict[str, float] | None

    @property
    def worst_segment(self) -> tuple[str, float]:
        """The bone whose volume changed most (by magnitude) and its change in %."""
        name = max(self.segments, key=lambda b: abs(self.segments[b]))
        return name, self.segments[name]

    def as_dict(self) -> dict:
        """The row as plain JSON values (a non-finite figure, e.g. a palm thickness with no
        ray hit, becomes None)."""
        def clean(x):
            if isinstance(x, dict):
                return {k: clean(v) for k, v in x.items()}
            return None if isinstance(x, float) and not np.isfinite(x) else x
        return clean(asdict(self))


def parse_poses(spec: str | None) -> list[str]:
    """``rest,fist`` -> names; ValueError naming the known poses for an unknown one."""
    names = [p.strip() for p in spec.split(",") if p.strip()] if spec else list(DEFAULT_POSES)
    bad = [p for p in names if p not in POSES and random_seed(p) is None]
    if bad or not names:
        raise UsdhandError(f"--poses: unknown pose {', '.join(bad) or '(none)'}; "
                        f"choose from {', '.join(POSES)}, {RANDOM}<seed>")
    return names


def random_seed(name: str) -> int | None:
    """The seed of a ``random<seed>`` pose name, else None."""
    tail = name[len(RANDOM):]
    return int(tail) if name.startswith(RANDOM) and tail.isdigit() else None


def pose_angles(rig, name: str) -> np.ndarray:
    """(1, 24) angles of a pose name of :func:`parse_poses`."""
    seed = random_seed(name)
    if seed is not None:
        return random_angles(rig.dofs, seed)[None]
    return angles_from_mapping(POSES[name]) if POSES[name] else \
        np.zeros((1, len(rig.dofs.names)))


def parse_stacks(spec: str | None, rig_stack: Sequence[str]) -> list[list[str]]:
    """``"sweep,palm,crease;lbs"`` -> stacks of stage names, every name checked against the
    registry (ValueError naming the known ones). Default: the rig's own stack, plus ``lbs``
    and ``dqs`` when they are registered."""
    if spec is None:
        stacks = [list(rig_stack)] + [[b] for b in BASELINES if b in registry.available()]
    else:
        stacks = [[s.strip() for s in part.split(",") if s.strip()] for part in spec.split(";")]
        if any(not s for s in stacks):
            raise UsdhandError(f"--deformers {spec!r}: an empty stack (stacks are separated by "
                            "';', stages by ',')")
    known = registry.available()
    for stack in stacks:
        for name in stack:
            if name not in known:
                raise UsdhandError(f"--deformers: unknown deformer {name!r}; known: "
                                f"{', '.join(known)}")
    return stacks


class QualityMeter:
    """Everything about one rigged mesh that the figures compare against, computed once:
    the welded mesh, its rest volume and edges, the bones of its triangles."""

    def __init__(self, rig, triangles: np.ndarray) -> None:
        self.rig = rig
        self.triangles = np.asarray(triangles, dtype=np.int64)
        self.mesh = welded_mesh(rig.rest_points, self.triangles)
        self.rest = self.mesh.points(rig.rest_points)
        self.rest_volume = float(self.mesh.volume(rig.rest_points))
        self.bone_source = "sweep" if rig.skin_indices is None or rig.skin_weights is None \
            else "skin"
        self.bones = triangle_bones(vertex_bones(rig)[self.mesh.representative],
                                    self.mesh.triangles)
        self.volume_bones = triangle_bones(sweep_vertex_bones(rig)[self.mesh.representative],
                                           self.mesh.triangles)
        self.parts = PartVolumes(self.mesh.triangles, self.volume_bones, len(BONES))
        self.rest_parts = self.parts(self.rest)
        self.mm = 1000.0 * rig.meters_per_unit

    def measure(self, points: np.ndarray, stack: str = "", pose: str = "") -> QualityRow:
        """The figures of posed ``points`` (N, 3) of the rig's mesh."""
        p = self.mesh.points(np.asarray(points, dtype=np.float64))
        closed = self.mesh.closed and self.rest_volume != 0
        volume = (100.0 * (float(self.mesh.volume(points)) / self.rest_volume - 1.0)
                  if closed else None)
        hits = self_intersections(p, self.mesh.triangles)
        kind = pair_kinds(self.bones, hits.pairs)
        length = [float(hits.lengths[kind == k].sum()) * self.mm for k in range(3)]
        count = [int((kind == k).sum()) for k in range(3)]
        ratio = edge_ratios(self.rest, p, self.mesh.triangles)
        parts = self.parts(p)
        segments = {b: 100.0 * (float(parts[i]) / float(self.rest_parts[i]) - 1.0)
                    for i, b in enumerate(BONES) if self.rest_parts[i] != 0}
        palm = None
        if self.rig.palm is not None:
            pc = palm_collapse(self.rig, self.triangles, np.asarray(points, dtype=np.float64))
            palm = {"thickness": pc.thickness, "crumple": pc.crumple, "flipped": pc.flipped}
        return QualityRow(stack, pose, self.bone_source, volume, length[0],
                          length[0] + length[1], length[2], len(hits), count[0],
                          count[0] + count[1], count[2], float(ratio.min()),
                          float(np.median(ratio)), float(ratio.max()), segments, palm)


def quality_report(rig, triangles: np.ndarray, poses: Sequence[str] = DEFAULT_POSES,
                   stacks: Sequence[Sequence[str]] | None = None,
                   progress: Callable[[int, int], None] | None = None) -> list[QualityRow]:
    """One :class:`QualityRow` per stack (default: :func:`parse_stacks`'s) and pose."""
    stacks = parse_stacks(None, rig.deformers) if stacks is None else [list(s) for s in stacks]
    meter = QualityMeter(rig, triangles)
    angles = np.concatenate([pose_angles(rig, p) for p in poses])
    rows, done, total = [], 0, len(stacks) * len(poses)
    for stack in stacks:
        posed = DeformerStack(rig, stack).evaluate(angles)
        if not np.all(np.isfinite(posed)):
            raise UsdhandError(f"deformer stack {','.join(stack)} produced non-finite points")
        for pose, pts in zip(poses, posed):
            rows.append(meter.measure(pts, ",".join(stack), pose))
            done += 1
            if progress is not None:
                progress(done, total)
    return rows


def _num(x: float | None, fmt: str) -> str:
    if x is None or not np.isfinite(x):
        return "n/a"
    return format(round(x, 3) + 0.0, fmt)  # no "-0.00"


def format_table(rows: Sequence[QualityRow]) -> str:
    """The rows as an aligned text table (the full per-bone list is in the JSON)."""
    head = ["stack", "pose", "volume %", "same/fold/contact mm", "pairs",
            "edge min/med/max", "worst segment %", "palm thick/crumple/flip"]
    body = []
    for r in rows:
        name, worst = r.worst_segment if r.segments else ("-", float("nan"))
        palm = ("-" if r.palm is None else
                f"{_num(r.palm['thickness'], '.3f')}/{_num(r.palm['crumple'], '.3f')}"
                f"/{r.palm['flipped']}")
        body.append([r.stack, r.pose, _num(r.volume_change, "+.2f"),
                     f"{r.same_mm:.1f}/{r.fold_mm:.1f}/{r.contact_mm:.1f}", str(r.pairs),
                     f"{r.edge_min:.3f}/{r.edge_median:.3f}/{r.edge_max:.3f}",
                     f"{name} {_num(worst, '+.1f')}", palm])
    return _aligned(head, body, {0, 1, 6})


def format_bones(rows: Sequence[QualityRow]) -> str:
    """Every bone's volume change in %: one row per bone, one column per stack and pose (the
    stacks numbered, their stages listed below the table)."""
    stacks = list(dict.fromkeys(r.stack for r in rows))
    head = ["bone"] + [f"#{stacks.index(r.stack) + 1} {r.pose}" for r in rows]
    body = [[b] + [_num(r.segments.get(b), "+.1f") for r in rows] for b in BONES]
    legend = [f"#{i + 1}: {s}" for i, s in enumerate(stacks)]
    return _aligned(head, body, {0}) + "\n" + "\n".join(legend)


def _aligned(head: list[str], body: list[list[str]], left: set[int]) -> str:
    """A header and rows as aligned text columns (``left`` the left-aligned ones)."""
    widths = [max(len(x) for x in col) for col in zip(head, *body)]
    lines = []
    for row in [head, *body]:
        lines.append("  ".join(x.ljust(w) if i in left else x.rjust(w)
                               for i, (x, w) in enumerate(zip(row, widths))).rstrip())
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
