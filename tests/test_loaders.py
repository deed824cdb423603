"""The loader registry (usdhand.io.loaders): missing files and unknown formats."""
from __future__ import annotations

import pytest

from usdhand.io.loaders import load_hand, supported_extensions
from usdhand.io.usdskel import read_usdskel

pxr = pytest.importorskip("pxr")




def test_missing_and_unknown_files(tmp_path):
    missing = tmp_path / "nope.glb"
    with pytest.raises(FileNotFoundError, match="nope.glb: no such file"):
        load_hand(missing)
    with pytest.raises(FileNotFoundError, match="no such file"):
        read_usdskel(tmp_path / "nope.usda")
    odd = tmp_path / "hand.fbx"
    odd.write_text("x")
    with pytest.raises(ValueError, match=r"hand\.fbx.*\.glb.*\.usda") as err:
        load_hand(odd)
    assert ".gltf" in str(err.value) and ".usdz" in str(err.value)
    assert set(supported_extensions()) == {".glb", ".gltf", ".usd", ".usda", ".usdc", ".usdz"}
    bad_usd = tmp_path / "bad.usda"
    bad_usd.write_text("this is not usd")
    with pytest.raises(ValueError, match="bad.usda"):
        load_hand(bad_usd)
