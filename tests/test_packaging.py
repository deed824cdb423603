"""The package as it installs: every subpackage listed for the wheel, the schema plugin and the
sample data found through importlib.resources, and ``import usdhand`` light (no pxr) while the
schema is still known to USD however pxr is loaded. (`.ci/check-wheel` builds the wheel,
installs it outside the checkout and runs the demo.)"""
from __future__ import annotations

import os
import subprocess
import sys
import tomllib

from conftest import ROOT

from usdhand.resources import sample_file, schema_dir


def _run(code: str, **env: str) -> subprocess.CompletedProcess:
    environ = {k: v for k, v in os.environ.items() if k != "PXR_PLUGINPATH_NAME"} | env
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=environ, cwd=ROOT.parent, timeout=120)


def test_every_package_folder_is_in_the_wheel_list():
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    on_disk = {".".join(p.parent.relative_to(ROOT).parts)
               for p in (ROOT / "usdhand").rglob("__init__.py")}
    mapped = {name: ROOT / folder for name, folder in tool["package-dir"].items()}
    assert set(tool["packages"]) == on_disk | set(mapped)
    for name, folder in mapped.items():
        assert (folder / "__init__.py").is_file(), name


def test_resources_are_the_shipped_files():
    assert (schema_dir() / "plugInfo.json").is_file()
    assert (schema_dir() / "generatedSchema.usda").is_file()
    assert sample_file("creases.json").is_file()
    assert schema_dir().name == "schemas" and sample_file("creases.json").parent.name == "samples"


def test_import_usdhand_does_not_load_pxr():
    r = _run("import sys, usdhand, usdhand.cli; "
             "print(sorted(m for m in sys.modules if m == 'pxr' or m.startswith('pxr.')))")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


CHECK = ("from pxr import Usd\n"
         "s = Usd.Stage.CreateInMemory(); p = s.DefinePrim('/M', 'Mesh')\n"
         "p.ApplyAPI('HandRigAPI'); assert p.HasAPI('HandRigAPI')\n"
         "d = Usd.SchemaRegistry().FindAppliedAPIPrimDefinition('HandRigAPI')\n"
         "assert 'hand:pose:angles' in d.GetPropertyNames(); print('ok')\n")


def test_schema_known_when_pxr_loads_after_usdhand():
    r = _run("import usdhand\n" + CHECK)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr


def test_schema_known_when_pxr_was_loaded_first():
    r = _run("from pxr import Usd\nimport usdhand\n" + CHECK)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr


def test_plugin_path_set_by_the_user_is_kept_as_it_is(tmp_path):
    """A user's own copy of the plugin on PXR_PLUGINPATH_NAME wins; usdhand adds no second."""
    import shutil

    copy = tmp_path / "handschema"
    shutil.copytree(schema_dir(), copy)
    r = _run("import os, usdhand\nprint(os.environ['PXR_PLUGINPATH_NAME'])\n" + CHECK,
             PXR_PLUGINPATH_NAME=str(copy))
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(copy), "ok"]
    r = _run("import os, usdhand\nprint(os.environ['PXR_PLUGINPATH_NAME'])\n" + CHECK,
             PXR_PLUGINPATH_NAME=str(tmp_path / "elsewhere"))
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [f"{schema_dir()}{os.pathsep}{tmp_path / 'elsewhere'}", "ok"]
