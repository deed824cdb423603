"""Validation rules: each rule finds its own corruption (and no other rule fires), all problems
are collected at once, rules are easy to add, and ``usdhand info`` summarizes a rig."""
from __future__ import annotations

import copy
import re

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, Vt

import usdhand
from usdhand.cli import main
from usdhand.errors import RigError
from usdhand.io.mesh_rules import validate_mesh
from usdhand.rig import rig_rules as rv
from usdhand.usd import rig_check as uv
from usdhand.usd.rig_check import read_rig

MESH = "/Hand/SampleHand"


@pytest.fixture(scope="module")
def rig():
    return usdhand.build_rig(usdhand.make_sample_hand(1500, "right"))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("validation")
    usdhand.write_sample(usdhand.make_sample_hand(1500, "left"), str(d / "hand.usda"))
    usdhand.rig_file(str(d / "hand.usda"), str(d / "rigged.usda"))
    usdhand.animate_file(str(d / "rigged.usda"), "fist", str(d / "anim.usda"), frames="1:12")
    usdhand.bake(str(d / "anim.usda"), str(d / "baked.usdc"))
    return d


def test_a_good_rig_has_no_problems(rig, files):
    assert rv.validate_rig(rig) == []
    for name in ("rigged.usda", "anim.usda", "baked.usdc"):
        stage = Usd.Stage.Open(str(files / name))
        assert uv.validate_rig_prim(stage.GetPrimAtPath(MESH)) == []


def _sweep(r, k=1):
    return r.sweeps[k]


CORRUPTIONS = {
    "rest point NaN": (lambda r: r.rest_points.__setitem__((3, 0), np.nan),
                       "restPointsFinite", "points"),
    "parent after child": (lambda r: r.parents.__setitem__(2, 7), "skeletonValid",
                           "hand:jointParents"),
    "joint inf": (lambda r: r.joint_positions.__setitem__((4, 2), np.inf), "skeletonValid",
                  "hand:jointRestPositions"),
    "flex axis not unit": (lambda r: r.axes.flex.__setitem__(6, r.axes.flex[6] * 2),
                           "skeletonValid", "hand:jointFlexAxes"),
    "zero hand length": (lambda r: setattr(r.frame, "length", 0.0), "frameValid",
                         "hand:frame:length"),
    "bad side": (lambda r: setattr(r.frame, "side", "up"), "frameValid", "hand:side"),
    "unknown dof": (lambda r: setattr(r.dofs, "names", ("bogus_flex",) + r.dofs.names[1:]),
                    "dofsKnown", "hand:dof:names"),
    "lower limit above 0": (lambda r: r.dofs.lower.__setitem__(5, 3.0), "limitsSane",
                            "hand:dof:lowerLimits"),
    "limit NaN": (lambda r: r.dofs.upper.__setitem__(0, np.nan), "limitsSane",
                  "hand:dof:upperLimits"),
    "limits swapped": (lambda r: (r.dofs.lower.__setitem__(4, 10.0),
                                  r.dofs.upper.__setitem__(4, -10.0)), "limitsSane",
                       "hand:dof:lowerLimits"),
    "key not a rotation": (lambda r: _sweep(r).frames.__setitem__(3, _sweep(r).frames[3] * 1.1),
                           "sweepKeysValid", "hand:sweep:keyRestOrientations"),
    "key joint out of range": (lambda r: _sweep(r).joints.__setitem__(5, 40), "sweepKeysValid",
                               "hand:sweep:keyJoints"),
    "blend above 1": (lambda r: _sweep(r).blend.__setitem__(1, 2.0), "sweepKeysValid",
                      "hand:sweep:keyBlend"),
    "params not increasing": (lambda r: _sweep(r).params.__setitem__(4, _sweep(r).params[2]),
                              "sweepKeysValid", "hand:sweep:keyRestPositions"),
    "too few keys": (lambda r: setattr(_sweep(r), "positions", _sweep(r).positions[:3]),
                     "sweepKeysValid", "hand:sweep:keyCounts"),
    "binding t NaN": (lambda r: r.bind_t.__setitem__((9, 2), np.nan), "bindingsValid",
                      "hand:binding:t"),
    "binding t outside [0, 1]": (lambda r: r.bind_t.__setitem__((9, 2), 1.5), "bindingsValid",
                                 "hand:binding:t"),
    "negative d": (lambda r: r.bind_tdh.__setitem__((9, 2, 1), -1.0), "bindingsValid",
                   "hand:binding:d"),
    "theta inf": (lambda r: r.bind_tdh.__setitem__((1, 0, 0), np.inf), "bindingsValid",
                  "hand:binding:theta"),
    "binding rows missing": (lambda r: setattr(r, "bind_t", r.bind_t[:-1]), "bindingsValid",
                             "hand:binding:t"),
    "negative weight": (lambda r: r.weights.__setitem__((0, slice(0, 2)), [-0.5, 1.5]),
                        "weightsNormalized", "primvars:hand:sweepWeights"),
    "weights sum to 0.5": (lambda r: r.weights.__setitem__(12, r.weights[12] * 0.5),
                           "weightsNormalized", "primvars:hand:sweepWeights"),
    "weight NaN": (lambda r: r.weights.__setitem__((12, 1), np.nan), "weightsNormalized",
                   "primvars:hand:sweepWeights"),
    "unknown deformer": (lambda r: setattr(r, "deformers", ["sweep", "bogus"]),
                         "deformersKnown", "hand:deformers"),
    "empty stack": (lambda r: setattr(r, "deformers", []), "deformersKnown", "hand:deformers"),
    "newer schema": (lambda r: setattr(r, "schema_version", 9), "schemaVersionSupported",
                     "hand:schemaVersion"),
}


@pytest.mark.parametrize("case", sorted(CORRUPTIONS))
def test_each_rule_finds_its_corruption(rig, case):
    corrupt, rule, attr = CORRUPTIONS[case]
    bad = copy.deepcopy(rig)
    corrupt(bad)
    problems = rv.validate_rig(bad)
    assert problems, case
    assert {p.rule for p in problems} == {rule}, problems
    assert any(p.where == attr for p in problems), problems
    with pytest.raises(RigError, match=re.escape(attr)):
        rv.check_rig(bad)


def test_all_problems_are_collected(rig):
    bad = copy.deepcopy(rig)
    for case in ("rest point NaN", "unknown deformer", "weight NaN", "limit NaN"):
        CORRUPTIONS[case][0](bad)
    rules = {p.rule for p in rv.validate_rig(bad)}
    assert rules == {"restPointsFinite", "deformersKnown", "weightsNormalized", "limitsSane"}
    with pytest.raises(rv.InvalidRigError) as info:
        rv.check_rig(bad)
    assert len(info.value.problems) == 4 and "3 more problems" in str(info.value)


def test_a_crashing_rule_is_a_problem_not_a_crash(rig):
    class Broken(rv.RigRule):
        name = "broken"

        def check(self, r):
            raise IndexError("boom")
            yield

    [p] = rv.validate_rig(rig, [Broken()])
    assert p.rule == "broken" and "IndexError: boom" in p.message


class PalmParamsInDomain(rv.RigRule):
    """What a palm rule looks like: it checks a field the lead adds later."""

    name = "palmParamsInDomain"
    description = "palm (u, v) bindings lie in [0, 1]^2"

    def check(self, r):
        uv_ = getattr(r, "palm_uv", None)
        if uv_ is not None and (uv_.min() < 0 or uv_.max() > 1):
            yield self.error("hand:palm:binding:uv", "outside the surface's domain")


def test_adding_a_rule_is_adding_an_object(rig, files, monkeypatch):
    bad = copy.deepcopy(rig)
    bad.palm_uv = np.array([[0.5, 1.2]])
    monkeypatch.setattr(rv, "RIG_RULES", [*rv.RIG_RULES, PalmParamsInDomain()])
    assert [p.rule for p in rv.validate_rig(bad)] == ["palmParamsInDomain"]
    # the same list is what the USD validation, read_rig, bake and info run
    monkeypatch.setattr(uv, "RIG_RULES", rv.RIG_RULES)

    class AlwaysFails(rv.RigRule):
        name = "alwaysFails"

        def check(self, r):
            yield self.error("hand:palm:grid", "no palm")

    uv.RIG_RULES.append(AlwaysFails())
    stage = Usd.Stage.Open(str(files / "anim.usda"))
    with pytest.raises(RigError, match="hand:palm:grid: no palm"):
        read_rig(stage.GetPrimAtPath(MESH))
    assert main(["info", str(files / "anim.usda")]) == 1


def test_mesh_rules(rig):
    tri = np.array([[0, 1, 2], [0, 0, 3], [1, 2, 4], [1, 2, 5], [2, 1, 6]])
    pts = np.random.default_rng(0).normal(size=(7, 3))
    rules = {p.rule: p.severity for p in validate_mesh(pts, tri)}
    assert rules == {"degenerateTriangles": "warning", "nonManifoldEdges": "warning"}
    assert [p.rule for p in validate_mesh(pts, tri + 5)] == ["topologyValid"]
    pts[2, 1] = np.nan
    assert validate_mesh(pts, tri)[0].rule == "pointsFinite"


# --- the USD attributes ---------------------------------------------------------------------

_STAGES: list[Usd.Stage] = []  # a prim needs its stage alive


def _mesh(path) -> Usd.Prim:
    stage = Usd.Stage.Open(str(path))
    _STAGES.append(stage)
    return stage.GetPrimAtPath(MESH)


def _edited(files, edit) -> Usd.Prim:
    """The mesh prim of anim.usda under an in-memory layer changed by ``edit(prim)``."""
    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.subLayerPaths.append(str(files / "anim.usda"))
    stage = Usd.Stage.Open(layer)
    _STAGES.append(stage)
    prim = stage.GetPrimAtPath(MESH)
    edit(prim)
    return prim


def _set(name, value, type_name=None):
    def edit(prim):
        attr = prim.GetAttribute(name)
        if type_name is not None:
            attr = prim.CreateAttribute(name, type_name)
        attr.Set(value)
    return edit


def _block(name):
    return lambda prim: prim.GetAttribute(name).Block()


USD_CORRUPTIONS = [
    (_block("hand:binding:h"), "hand:binding:h", "missing"),
    (_block("hand:sweep:keyRestOrientations"), "hand:sweep:keyRestOrientations", "missing"),
    (_set("hand:jointParents", Vt.IntArray([-1, 0, 1])), "hand:jointParents",
     "3 values, expected 25 (one per hand:joints entry)"),
    (_set("hand:sweep:keyCounts", Vt.IntArray([14, 17, 17, 17, 16])), "hand:sweep:keyJoints",
     "expected 81 (one per key: the sum of hand:sweep:keyCounts)"),
    (_set("hand:sweep:keyCounts", Vt.IntArray([14, 17, 17, 3, 31])), "hand:sweep:keyCounts",
     "needs >= 4"),
    (_set("hand:dof:names", ["bogus"] * 25), "hand:dof:names", "unknown DOF name"),
    (_set("hand:schemaVersion", 7), "hand:schemaVersion", "newer than this usdhand"),
    (_set("hand:frame:origin", (np.nan, 0.0, 0.0)), "hand:frame:origin", "NaN or infinite"),
    (_set("faceVertexIndices", Vt.IntArray([0, 1, 99999])), "faceVertexCounts", "indices"),
]


@pytest.mark.parametrize("edit,attr,words", USD_CORRUPTIONS,
                         ids=[f"{c[1]}-{c[2][:12]}" for c in USD_CORRUPTIONS])
def test_attribute_rules(files, edit, attr, words):
    prim = _edited(files, edit)
    problems = uv.validate_rig_prim(prim)
    assert any(p.where == f"{MESH}.{attr}" and words in p.message for p in problems), problems
    with pytest.raises(RigError, match=re.escape(attr)):
        read_rig(prim)


def test_attribute_of_the_wrong_type(files, monkeypatch):
    """HandRigAPI's own attributes take their schema type whatever a layer authors, so the
    type rule matters for data the schema does not (yet) define, such as new palm data."""
    spec = uv.AttributeSpec("hand:palm:knots", Sdf.ValueTypeNames.DoubleArray, "any")
    monkeypatch.setattr(uv, "ATTRIBUTES", [*uv.ATTRIBUTES, spec])
    prim = _edited(files, _set("hand:palm:knots", Vt.FloatArray([0, 1]),
                               Sdf.ValueTypeNames.FloatArray))
    assert [str(p) for p in uv.validate_rig_prim(prim)] == \
        [f"{MESH}.hand:palm:knots: type float[], expected double[]"]
    prim = _edited(files, lambda p: None)
    assert [str(p) for p in uv.validate_rig_prim(prim)] == [f"{MESH}.hand:palm:knots: missing"]


def test_baked_points_are_checked(files):
    def bad(prim):
        attr = prim.GetAttribute("points")
        a = np.array(attr.Get(3))
        a[0, 0] = np.inf
        attr.Set(Vt.Vec3fArray.FromNumpy(a.astype(np.float32)), 3)

    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.subLayerPaths.append(str(files / "baked.usdc"))
    stage = Usd.Stage.Open(layer)
    bad(stage.GetPrimAtPath(MESH))
    [p] = uv.validate_rig_prim(stage.GetPrimAtPath(MESH))
    assert p.rule == "bakedPointsValid" and "time 3" in p.message


def test_check_rig_prim_returns_the_stored_rig(files):
    prim = _mesh(files / "anim.usda")
    a, b = uv.check_rig_prim(prim), read_rig(prim, validate=False)
    np.testing.assert_array_equal(a.weights, b.weights)
    np.testing.assert_array_equal(a.bind_tdh, b.bind_tdh)


# --- usdhand info -----------------------------------------------------------------------------

def test_info_summarizes_a_baked_rig(files, capsys):
    assert main(["info", str(files / "baked.usdc")]) == 0
    out = capsys.readouterr().out
    rig = read_rig(_mesh(files / "baked.usdc"))
    assert f"prim {MESH}: {rig.n_points} vertices" in out
    assert "left hand" in out and "25 joints" in out and "25 DOFs" in out
    assert "wrist > index_cmc > index_mp > index_pip > index_dip > index_tip" in out
    for k, s in enumerate(rig.sweeps):
        assert f"{s.name}: {len(s.positions)} keys, {int(np.sum(rig.weights[:, k] > 0))} " \
               "vertices bound" in out
    lo, hi = rig.dofs.lower[0], rig.dofs.upper[0]
    assert re.search(rf"thumb_cmc_flex\s+\[\s*{lo:.1f},\s*{hi:.1f}\]", out)
    assert "stack: sweep" in out
    assert "poses (hand:pose:angles): 12 samples, time 1 to 12" in out
    assert "baked points: 12 samples, time 1 to 12" in out
    assert "validation: ok (0 errors, 0 warnings)" in out


def test_info_shows_data_it_has_no_section_for(files, capsys, tmp_path):
    """New rig data (here made-up volume-stage attributes) appears in the summary without new
    code."""
    out_file = tmp_path / "palm.usda"
    layer = Sdf.Layer.CreateNew(str(out_file))
    layer.subLayerPaths.append(str(files / "rigged.usda"))
    stage = Usd.Stage.Open(layer)
    prim = stage.GetPrimAtPath(MESH)
    prim.CreateAttribute("hand:volume:restPoints", Sdf.ValueTypeNames.Point3dArray).Set(
        Vt.Vec3dArray.FromNumpy(np.zeros((12, 3))))
    prim.CreateAttribute("hand:volume:segments", Sdf.ValueTypeNames.TokenArray).Set(["mp"])
    layer.Save()
    assert main(["info", str(out_file)]) == 0
    out = capsys.readouterr().out
    assert "hand:volume:restPoints (point3d[]): 12 values" in out
    assert "hand:volume:segments (token[]): 1 values" in out
    assert "grid 5 x 6 interpolation points" in out and "thenar:" in out
    assert "poses (none): none" in out and "baked points: none" in out


def test_info_on_an_unreadable_rig_still_summarizes(files, capsys):
    prim = _edited(files, _block("hand:sweep:keyJoints"))
    from usdhand.usd.info import SECTIONS

    problems, r = uv.validate_and_read(prim)
    assert r is None and [p.where for p in problems] == [f"{MESH}.hand:sweep:keyJoints"]
    lines = {title: fn(prim, r) for title, fn in SECTIONS}
    assert lines["joints"] == ["(rig not readable)"] and "stack: sweep" in lines["deformers"][0]
    assert UsdGeom.Mesh(prim)


def test_the_real_glb_hand_validates_through_the_cli(glb_path, glb_asset, tmp_path, capsys):
    rigged, anim, baked = tmp_path / "r.usda", tmp_path / "a.usda", tmp_path / "b.usdc"
    assert main(["rig", str(glb_path), "-o", str(rigged)]) == 0
    assert main(["animate", str(rigged), "--preset", "grasp", "-o", str(anim),
                 "--frames", "1:5"]) == 0
    assert main(["bake", str(anim), "-o", str(baked)]) == 0
    capsys.readouterr()
    assert main(["info", str(baked)]) == 0
    out = capsys.readouterr().out
    assert f"{len(glb_asset.points)} vertices" in out and "(skin weights)" in out
    assert "baked points: 5 samples, time 1 to 5" in out and "validation: ok (0 errors" in out
    # a damaged copy of the rigged layer is refused, naming the attribute
    bad = over_text(rigged, tmp_path / "bad.usda", "hand:binding:d", "-1")
    assert main(["info", str(bad)]) == 1
    assert "hand:binding:d: negative distances" in capsys.readouterr().out


def over_text(src, out, attr, value):
    """A copy of a .usda layer with the first number of ``attr``'s array replaced."""
    text = src.read_text()
    i = text.index(f" {attr} = [") + len(f" {attr} = [")
    j = text.index(",", i)
    out.write_text(text[:i] + value + text[j:])
    return out
