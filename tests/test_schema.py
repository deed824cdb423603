"""The HandRigAPI schema plugin: registered by ``import usdhand``, every attribute documented,
and the generated files in step with schemas/schema.usda."""
from __future__ import annotations

import subprocess
import sys

from conftest import ROOT
from pxr import Sdf, Usd, UsdGeom

import usdhand  # noqa: F401


def test_schema_is_registered_and_documented():
    definition = Usd.SchemaRegistry().FindAppliedAPIPrimDefinition("HandRigAPI")
    assert definition is not None
    names = definition.GetPropertyNames()
    assert "hand:pose:dofs" in names and "hand:pose:angles" in names
    source = Sdf.Layer.FindOrOpen(str(ROOT / "schemas" / "schema.usda"))
    cls = source.GetPrimAtPath("/HandRigAPI")
    assert sorted(p.name for p in cls.properties) == sorted(names)
    for prop in cls.properties:
        assert len(prop.documentation.strip()) > 20, prop.name


def test_every_rig_attribute_the_code_writes_is_in_the_schema(sample_rig):
    from usdhand.usd.rigio import write_rig

    stage = Usd.Stage.CreateInMemory()
    mesh = UsdGeom.Mesh.Define(stage, "/Hand")
    write_rig(mesh.GetPrim(), sample_rig)
    written = {a.GetName() for a in mesh.GetPrim().GetAuthoredAttributes()
               if a.GetName().startswith(("hand:", "primvars:hand:"))}
    declared = set(Usd.SchemaRegistry().FindAppliedAPIPrimDefinition("HandRigAPI")
                   .GetPropertyNames())
    assert written <= declared
    assert mesh.GetPrim().HasAPI("HandRigAPI")


def test_generated_files_match_the_source(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pxr.Usd.usdGenSchema", "-q",
                        str(ROOT / "schemas" / "schema.usda"), str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    ours = (ROOT / "schemas" / "generatedSchema.usda").read_text()
    assert (tmp_path / "generatedSchema.usda").read_text() == ours
