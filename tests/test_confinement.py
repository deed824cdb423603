"""The guards' input side: files named inside an input are confined and bounded; hostile
glTFs (URIs, deep chains, deep JSON, out-of-range transforms) give exit 2 and one line naming
the file (and node/buffer); strace shows no file outside the input's folder is ever opened.

glTF buffer URIs resolve only to regular files inside the glTF's folder tree; USD asset paths
(sublayers, references, payloads, clips) only to regular files (no FIFO, device, folder, URI
scheme or /proc file), and, with ``USDHAND_ASSET_ROOTS`` set, inside the input's folder tree
or those folders. The fixtures are built from the sample hand (tests/gltf_hostile.py)."""
from __future__ import annotations

import copy
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from gltf_hostile import (
    HOSTILE_URIS,
    chain_doc,
    deep_json,
    ibm_doc,
    leak_doc,
    pack,
    sample_doc,
)
from pxr import Sdf, Usd, UsdGeom

import usdhand
import usdhand.io.gltf as gltf_mod
from usdhand.cli import main
from usdhand.io.confine import ConfinementError, read_regular, resolve_inside
from usdhand.io.gltf import GltfError, read_gltf

STRACE = "/usr/bin/strace"
CANARY = b"CANARY-" + bytes(range(256)) * 8  # 2,055 recognisable bytes outside the input


@pytest.fixture(scope="module")
def hand() -> tuple[dict, bytes]:
    return sample_doc()


@pytest.fixture
def tree(tmp_path) -> dict[str, Path]:
    """``in/`` holds the inputs, ``out/`` the outputs, ``outside/secret.bin`` the canary."""
    t = {k: tmp_path / k for k in ("in", "out", "outside")}
    for p in t.values():
        p.mkdir()
    t["secret"] = t["outside"] / "secret.bin"
    t["secret"].write_bytes(CANARY)
    return t


def one_line(capsys, args: list[str], *words: str) -> str:
    """Run the CLI in-process: exit 2, exactly one line, ``usdhand VERB: error:`` and
    ``words`` in it."""
    rc = main(args)
    err = capsys.readouterr().err
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("usdhand: warning:")]
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith(f"usdhand {args[0]}: error: "), err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def st_bytes(usda: Path) -> bytes:
    """``primvars:st`` of the rigged mesh, back as the uint8 bytes a leak would carry."""
    stage = Usd.Stage.Open(str(usda))
    mesh = next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    st = np.array(mesh.GetAttribute("primvars:st").Get())
    gl = np.stack([st[:, 0], 1.0 - st[:, 1]], axis=1)
    return np.round(gl * 255).astype(np.uint8).tobytes()


# --- glTF buffer URIs ------------------------------------------------------------------------

def test_the_leak_fixture_reads_a_buffer_inside_the_folder(hand, tree, capsys):
    """The control: the same sparse-uint8 TEXCOORD_0 reading a file INSIDE the folder brings
    its bytes out of primvars:st (so the refusals below are what stops a leak)."""
    (tree["in"] / "inside.bin").write_bytes(CANARY)
    doc, blob = leak_doc(*hand, "inside.bin", len(CANARY))
    src = pack(tree["in"] / "hand.glb", doc, blob)
    assert main(["rig", str(src), "-o", str(tree["out"] / "r.usda")]) == 0
    leaked = st_bytes(tree["out"] / "r.usda")  # 2 bytes per vertex: 2,000 here
    assert len(leaked) == 2000 and leaked == CANARY[:2000]


@pytest.mark.parametrize("name", sorted(HOSTILE_URIS))
@pytest.mark.parametrize("kind", ["glb", "gltf"])
def test_hostile_buffer_uris_are_refused(hand, tree, capsys, name, kind):
    uri = HOSTILE_URIS[name]
    doc, blob = leak_doc(*hand, uri, 1 << 30 if name == "zero" else len(CANARY))
    src = tree["in"] / f"hand.{kind}"
    pack(src, doc, blob, "glb" if kind == "glb" else "embedded")
    line = one_line(capsys, ["rig", str(src), "-o", str(tree["out"] / "r.usda")],
                    str(src), "buffers[1]")
    assert "root:" not in line and "CANARY" not in line  # no content of a file in the line
    assert list(tree["out"].iterdir()) == []


@pytest.mark.parametrize("how", ["symlink_file", "symlink_dir", "dotdot_sibling",
                                 "absolute_canary"])
def test_escapes_to_a_file_outside_are_refused(hand, tree, capsys, how):
    if how == "symlink_file":
        (tree["in"] / "link.bin").symlink_to(tree["secret"])
        uri = "link.bin"
    elif how == "symlink_dir":
        (tree["in"] / "data").symlink_to(tree["outside"], target_is_directory=True)
        uri = "data/secret.bin"
    elif how == "dotdot_sibling":
        uri = "../outside/secret.bin"
    else:
        uri = str(tree["secret"])
    doc, blob = leak_doc(*hand, uri, len(CANARY))
    src = pack(tree["in"] / "hand.glb", doc, blob)
    one_line(capsys, ["rig", str(src), "-o", str(tree["out"] / "r.usda")], str(src),
             "buffers[1]", "outside" if how != "absolute_canary" else "absolute")


def test_an_inside_symlink_and_subfolder_are_fine(hand, tree):
    (tree["in"] / "sub").mkdir()
    (tree["in"] / "sub" / "real.bin").write_bytes(CANARY)
    (tree["in"] / "alias.bin").symlink_to(tree["in"] / "sub" / "real.bin")
    for uri in ("sub/real.bin", "alias.bin", "./sub/../alias.bin", "sub%2Freal.bin"):
        doc, blob = leak_doc(*hand, uri, len(CANARY))
        asset = read_gltf(pack(tree["in"] / "hand.glb", doc, blob))
        assert asset.uvs is not None


@pytest.mark.parametrize("what", ["fifo", "folder", "short", "long"])
def test_special_and_wrong_size_files_are_refused(hand, tree, what):
    target = tree["in"] / "buf.bin"
    if what == "fifo":
        os.mkfifo(target)
    elif what == "folder":
        target.mkdir()
    else:
        target.write_bytes(CANARY[:100] if what == "short" else CANARY + b"x")
    doc, blob = leak_doc(*hand, "buf.bin", len(CANARY))
    src = pack(tree["in"] / "hand.glb", doc, blob)
    expect = {"fifo": "is a FIFO, not a regular file", "folder": "is a folder",
              "short": f"has 100 bytes, but {len(CANARY)} are declared",
              "long": f"has {len(CANARY) + 1} bytes, but {len(CANARY)} are declared"}[what]
    with pytest.raises(GltfError, match=re.escape(expect)) as err:
        read_gltf(src)  # a FIFO would block an open(): it is refused before any open
    assert str(err.value).startswith(f"{src}: buffers[1] uri 'buf.bin'")


def test_data_uris_are_bounded_by_byte_length(hand, tree):
    import base64

    doc, blob = copy.deepcopy(hand[0]), hand[1]
    payload = base64.b64encode(blob + bytes(1 << 20)).decode()  # 1 MiB more than declared
    doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + payload
    src = tree["in"] / "big.gltf"
    src.write_text(json.dumps(doc))
    with pytest.raises(GltfError, match=r"big\.gltf: buffers\[0\] data URI holds about "
                                        r"\d+ bytes, more than its byteLength"):
        read_gltf(src)


def test_resolve_inside_and_read_regular(tmp_path):
    (tmp_path / "a.bin").write_bytes(b"1234")
    real = resolve_inside(tmp_path, "a.bin", "x")
    assert real == Path(os.path.realpath(tmp_path / "a.bin"))
    assert read_regular(real, "x", size=4) == b"1234"
    with pytest.raises(ConfinementError, match="has 4 bytes, but 5 are declared"):
        read_regular(real, "x", size=5)
    with pytest.raises(ConfinementError, match="more than the 3"):
        read_regular(real, "x", limit=3)
    with pytest.raises(ConfinementError, match="a system file"):
        resolve_inside("/", "/proc/self/status", "x", allow_absolute=True, confine=False)
    with pytest.raises(ConfinementError, match="is a character device, not a regular file"):
        read_regular("/dev/null", "x")  # swapped in after the check: refused on the descriptor
    with pytest.raises(ConfinementError, match="resolves to .*, outside the input's folder"):
        resolve_inside(tmp_path / "sub", "../a.bin", "x")


# --- bounded work on the node graph and the JSON -------------------------------------------

def _counted_names(monkeypatch) -> list[int]:
    calls = [0]
    real = gltf_mod._Gltf.node_name

    def node_name(self, i):
        calls[0] += 1
        return real(self, i)

    monkeypatch.setattr(gltf_mod._Gltf, "node_name", node_name)
    return calls


@pytest.mark.parametrize("rename", [None, "index-finger-tip"])
def test_a_20k_node_chain_is_linear_work(hand, tree, monkeypatch, rename):
    """A 20,000-node parent chain above the joints (one joint renamed, so every chain node
    is a candidate) finishes, with work linear in the nodes: node names looked up at most
    6 per node, at 2,000 and at 20,000 nodes alike (the old full-path walk was quadratic:
    20k nodes hung). Timing is in benchmarks/bench_gltf.py."""
    name = "wrist" if rename is None else "index_tip"  # sample source names are canonical
    calls = _counted_names(monkeypatch)
    per_node = []
    for n in (2000, 20000):
        src = pack(tree["in"] / f"chain{n}.glb", chain_doc(hand[0], n, rename and name),
                   hand[1])
        calls[0] = 0
        if rename is None:
            asset = read_gltf(src)
            assert asset.source_joint_names[0] == "wrist"
        else:
            with pytest.raises(GltfError, match=r"misses canonical joint\(s\) index_tip"):
                read_gltf(src)
        per_node.append(calls[0] / n)
    assert max(per_node) <= 6, per_node


def test_a_deep_chain_rigs_through_the_cli(hand, tree, capsys):
    src = pack(tree["in"] / "deep.glb", chain_doc(hand[0], 20000), hand[1])
    assert main(["rig", str(src), "-o", str(tree["out"] / "r.usda")]) == 0


@pytest.mark.parametrize("container", ["gltf", "glb"])
def test_json_nested_200k_deep_is_one_line(tree, capsys, container):
    js = deep_json(200_000)
    src = tree["in"] / f"deep.{container}"
    if container == "gltf":
        src.write_bytes(js)
    else:
        js += b" " * (-len(js) % 4)
        import struct

        src.write_bytes(struct.pack("<III", 0x46546C67, 2, 20 + len(js))
                        + struct.pack("<II", len(js), 0x4E4F534A) + js)
    one_line(capsys, ["rig", str(src), "-o", str(tree["out"] / "r.usda")], str(src),
             "nested too deeply")


def test_node_graph_cycles_and_bad_counts(hand, tree):
    doc = copy.deepcopy(hand[0])
    doc["nodes"][3]["children"] = [3]
    with pytest.raises(GltfError, match=r"cycle at nodes\[3\] \(thumb_ip\)"):
        read_gltf(pack(tree["in"] / "self.glb", doc, hand[1]))
    doc = copy.deepcopy(hand[0])
    doc["nodes"][1]["children"], doc["nodes"][2]["children"] = [2], [1]
    doc["nodes"][-1]["children"].remove(1)
    doc["nodes"][-1]["children"].remove(2)
    with pytest.raises(GltfError, match=r"cycle at nodes\[1\] \(thumb_cmc\)"):
        read_gltf(pack(tree["in"] / "cycle.glb", doc, hand[1]))
    doc = copy.deepcopy(hand[0])
    doc["accessors"][0]["count"] = 1 << 40
    with pytest.raises(GltfError, match=r"accessors\[0\] \(.*POSITION\) count must be an "
                                        r"integer in \[0, 4194304\]"):
        read_gltf(pack(tree["in"] / "count.glb", doc, hand[1]))
    # one zero-filled 4M-vertex accessor used by 8 primitives: refused at the 3rd, after
    # 2 x 12.6M numbers, never 100M
    doc = copy.deepcopy(hand[0])
    doc["accessors"].append({"componentType": 5126, "type": "VEC3", "count": (1 << 22) - 1})
    doc["meshes"][0]["primitives"] = [{"attributes": {"POSITION": len(doc["accessors"]) - 1}}
                                      for _ in range(8)]
    with pytest.raises(GltfError, match=r"primitives\[2\] POSITION\): the accessors read "
                                        r"hold more than 33554432 numbers in all"):
        read_gltf(pack(tree["in"] / "alias.glb", doc, hand[1]))


# --- transforms out of range ---------------------------------------------------------------

def test_out_of_range_transforms_name_the_node(hand, tree, capsys):
    doc, blob = ibm_doc(*hand, joint=6, value=1e30)
    src = pack(tree["in"] / "ibm.glb", doc, blob)
    one_line(capsys, ["rig", str(src), "-o", str(tree["out"] / "r.usda")], str(src),
             "joint index_mp", "nodes[6] (index_mp)", "inverse bind matrix", "out of range")
    doc = copy.deepcopy(hand[0])
    doc["nodes"][4]["matrix"][13] = 1e30
    src = pack(tree["in"] / "node.glb", doc, hand[1])
    one_line(capsys, ["rig", str(src), "-o", str(tree["out"] / "r.usda")], str(src),
             "nodes[4] (thumb_tip).matrix out of range")
    doc = copy.deepcopy(hand[0])
    del doc["nodes"][5]["matrix"]
    doc["nodes"][5]["translation"] = [0, float("nan"), 0]
    src = tree["in"] / "nan.gltf"
    pack(src, doc, hand[1], "embedded")
    one_line(capsys, ["rig", str(src), "-o", str(tree["out"] / "r.usda")], str(src),
             "nodes[5] (index_cmc).translation holds NaN or infinite values")
    assert list(tree["out"].iterdir()) == []


def test_a_product_that_overflows_names_the_node(hand, tree):
    """Each scale is in range (1e5) but 62 of them multiply past the float range."""
    doc = copy.deepcopy(hand[0])
    nodes = doc["nodes"]
    arm = len(nodes) - 1
    first = len(nodes)
    for i in range(62):
        nodes.append({"name": f"s{i}", "scale": [1e5, 1e5, 1e5],
                      "children": [first + i + 1] if i < 61 else nodes[arm]["children"]})
    nodes[arm]["children"] = [first]
    with pytest.raises(GltfError, match=r"nodes\[\d+\] \(s61\): world transform out of range"):
        read_gltf(pack(tree["in"] / "overflow.glb", doc, hand[1]))


# --- strace: nothing outside the input's folder is opened ----------------------------------

def _strace_opens(tmp_path: Path, args: list[str]) -> tuple[subprocess.CompletedProcess,
                                                            list[str]]:
    log = tmp_path / "strace.log"
    r = subprocess.run([STRACE, "-f", "-qq", "-e", "trace=open,openat,openat2,creat", "-o",
                        str(log), sys.executable, "-m", "usdhand.cli", *args],
                       capture_output=True, text=True, check=False, timeout=300,
                       stdin=subprocess.DEVNULL)
    opened = re.findall(r'open(?:at2?)?\((?:AT_FDCWD|\d+), "([^"]+)"|creat\("([^"]+)"',
                        log.read_text())
    return r, [a or b for a, b in opened]


def _can_strace() -> str | None:
    if not os.path.exists(STRACE):
        return f"{STRACE} is not installed (apt-get install -y strace)"
    r = subprocess.run([STRACE, "-f", "-o", os.devnull, "true"], capture_output=True,
                       check=False)
    return None if r.returncode == 0 else f"strace cannot trace here: {r.stderr[:200]!r}"


@pytest.mark.skipif(_can_strace() is not None, reason=str(_can_strace()))
def test_strace_sees_no_open_outside_the_input_folder(hand, tree):
    """Every hostile URI (and the escapes through symlinks, .. and absolute paths to the
    canary) under strace -f: exit 2, and no open() of the canary, of /etc/passwd, of
    /proc/self/environ, /dev/zero or /dev/stdin, nor of anything under the test's folder
    except the input folder (and the output folder, which stays empty)."""
    (tree["in"] / "link.bin").symlink_to(tree["secret"])
    uris = dict(HOSTILE_URIS, symlink="link.bin", sibling="../outside/secret.bin",
                canary=str(tree["secret"]))
    docs = {}
    for name, uri in uris.items():
        doc, blob = leak_doc(*hand, uri, 1 << 30 if name == "zero" else len(CANARY))
        docs[name] = pack(tree["in"] / f"{name}.glb", doc, blob)
    root = tree["in"].parent
    for name, src in docs.items():
        r, opened = _strace_opens(root, ["rig", str(src), "-o", str(tree["out"] / "r.usda")])
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert any(p == str(src) for p in opened), "strace saw no open of the input"
        real = [os.path.realpath(p) for p in opened]
        bad = [p for p in real if p in ("/etc/passwd", "/dev/zero") or
               p.startswith("/proc/") and p.endswith("/environ") or
               p == os.path.realpath(tree["secret"]) or
               (p.startswith(str(root) + os.sep) and not
                p.startswith((str(tree["in"]) + os.sep, str(tree["out"]) + os.sep,
                              str(root / "strace.log"))))]
        assert bad == [], (name, bad)
        assert "/dev/stdin" not in opened and list(tree["out"].iterdir()) == []


@pytest.mark.skipif(_can_strace() is not None, reason=str(_can_strace()))
def test_strace_strict_usd_opens_nothing_outside(tree, monkeypatch):
    """USD in strict mode (USDHAND_ASSET_ROOTS set): a crate root whose sublayer names the
    canary (a valid USD layer outside the folder) is refused before any process, the crate
    probe's child included, opens the canary."""
    secret = tree["outside"] / "secret.usda"
    Sdf.Layer.CreateNew(str(secret)).Save()
    usdhand.write_sample(usdhand.make_sample_hand(1000, "right"), str(tree["in"] / "h.usda"))
    layer = Sdf.Layer.CreateAnonymous(".usdc")
    layer.subLayerPaths.append("./h.usda")
    layer.subLayerPaths.append("../outside/secret.usda")
    src = tree["in"] / "root.usdc"
    assert layer.Export(str(src))
    monkeypatch.setenv("USDHAND_ASSET_ROOTS", str(tree["out"]))
    r, opened = _strace_opens(tree["in"].parent, ["info", str(src)])
    assert r.returncode == 2 and "outside the input's folder" in r.stderr, r.stderr
    assert str(src) in opened
    assert os.path.realpath(secret) not in [os.path.realpath(p) for p in opened]


# --- USD asset paths ------------------------------------------------------------------------

@pytest.fixture(scope="module")
def rigged_files(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("rigged")
    usdhand.write_sample(usdhand.make_sample_hand(1000, "right"), str(d / "hand.usda"))
    usdhand.rig_file(str(d / "hand.usda"), str(d / "rigged.usda"))
    return d


@pytest.fixture
def usd_hand(tree, rigged_files) -> Path:
    """``in/rigged.usda`` (sublayering ``./hand.usda`` beside it)."""
    for name in ("hand.usda", "rigged.usda"):
        (tree["in"] / name).write_bytes((rigged_files / name).read_bytes())
    return tree["in"] / "rigged.usda"


def _user_layer(folder: Path, name: str, sub: str | None = None, ref: str | None = None,
                base: str = "./rigged.usda") -> Path:
    layer = Sdf.Layer.CreateNew(str(folder / name))
    layer.subLayerPaths.append(base)
    if sub:
        layer.subLayerPaths.insert(0, sub)
    if ref:
        prim = Sdf.CreatePrimInLayer(layer, "/Extra")
        prim.specifier = Sdf.SpecifierDef
        prim.referenceList.Prepend(Sdf.Reference(ref))
    layer.Save()
    return folder / name


@pytest.mark.parametrize("case,words", [
    ("fifo", "is a FIFO, not a regular file"),
    ("zero", "/dev/zero, a system file"),
    ("environ", "a system file"),
    ("http", "http: URIs are not read"),
    ("folder", "is a folder, not a regular file"),
])
@pytest.mark.parametrize("where", ["sub", "ref"])
def test_usd_asset_paths_to_special_files_are_refused(usd_hand, tree, capsys, case, words,
                                                      where):
    """Sublayers and references: exit 2 and one line naming the input and the asset path.
    The FIFO runs in a child with a timeout (an open() of it would block)."""
    target = {"fifo": "./pipe", "zero": "/dev/zero", "environ": "/proc/self/environ",
              "http": "http://127.0.0.1:9/a.usda", "folder": "./sub"}[case]
    if case == "fifo":
        os.mkfifo(tree["in"] / "pipe")
    (tree["in"] / "sub").mkdir()
    src = _user_layer(tree["in"], "user.usda", **{where: target})
    args = ["bake", str(src), "-o", str(tree["out"] / "b.usdc"), "--frames", "1:2"]
    if case != "fifo":
        one_line(capsys, args, str(src), target, words)
    else:
        r = subprocess.run([sys.executable, "-m", "usdhand.cli", *args], capture_output=True,
                           text=True, timeout=300, check=False, stdin=subprocess.DEVNULL)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1, r.stderr
        assert str(src) in lines[0] and target in lines[0] and words in lines[0], lines[0]
    assert list(tree["out"].iterdir()) == []


def test_strict_mode_confines_usd_to_the_folder_tree(usd_hand, tree, capsys, monkeypatch):
    outside = tree["outside"] / "rigged.usda"
    outside.write_bytes(usd_hand.read_bytes())
    (tree["outside"] / "hand.usda").write_bytes((tree["in"] / "hand.usda").read_bytes())
    for name, kw in {"abs.usda": {"base": str(outside)},
                     "rel.usda": {"base": "../outside/rigged.usda"},
                     "ref.usda": {"ref": "../outside/hand.usda"}}.items():
        src = _user_layer(tree["in"], name, **kw)
        assert main(["info", str(src)]) == 0  # default: a regular USD file anywhere
        capsys.readouterr()
        monkeypatch.setenv("USDHAND_ASSET_ROOTS", str(tree["out"]))
        one_line(capsys, ["info", str(src)], str(src), "outside the input's folder",
                 str(tree["in"]))
        monkeypatch.setenv("USDHAND_ASSET_ROOTS", str(tree["outside"]))  # a trusted root
        assert main(["info", str(src)]) == 0
        capsys.readouterr()
        monkeypatch.delenv("USDHAND_ASSET_ROOTS")
    inside = _user_layer(tree["in"], "inside.usda")
    monkeypatch.setenv("USDHAND_ASSET_ROOTS", str(tree["out"]))
    assert main(["info", str(inside)]) == 0


# --- crease files, masks and joint maps named on the command line --------------------------

LOADERS = {"mask.png": "from usdhand.rig.crease_files import load_crease_source as f; "
                        "f(sys.argv[1], 1.0)",
           "creases.json": "from usdhand.rig.crease_files import load_crease_source as f; "
                           "f(sys.argv[1], 1.0)",
           "map.json": "from usdhand.io.jointmap import load_joint_map as f; f(sys.argv[1])"}


@pytest.mark.parametrize("name", sorted(LOADERS))
def test_a_named_fifo_is_refused_without_blocking(tree, name):
    """A crease file, mask or joint map that is a FIFO (the reader runs in a child with a
    timeout: an open() of it would block)."""
    fifo = tree["in"] / name
    os.mkfifo(fifo)
    r = subprocess.run([sys.executable, "-c", f"import sys; {LOADERS[name]}", str(fifo)],
                       capture_output=True, text=True, timeout=120, check=False,
                       stdin=subprocess.DEVNULL)
    assert r.returncode == 1 and f"{fifo} is a FIFO, not a regular file" in r.stderr, r.stderr


@pytest.mark.parametrize("option", ["--creases", "--joint-map"])
def test_deep_json_in_a_named_file_is_one_line(usd_hand, tree, capsys, option):
    deep = tree["in"] / "deep.json"
    deep.write_bytes(b"[" * 100_000 + b"]" * 100_000)
    one_line(capsys, ["rig", str(tree["in"] / "hand.usda"), "-o", str(tree["out"] / "r.usda"),
                      option, str(deep)], str(deep), "nested too deeply")


def test_usdskel_bind_transform_out_of_range_names_the_joint(hand, tree, capsys):
    from pxr import UsdSkel, Vt

    from usdhand.usd.assetio import new_stage_for

    asset = read_gltf(pack(tree["in"] / "ok.glb", *hand))
    src = tree["in"] / "skel.usda"
    stage = new_stage_for(asset, src)
    skel = next(UsdSkel.Skeleton(p) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    m = np.array(skel.GetBindTransformsAttr().Get())
    m[6, 3, :3] = 1e30
    skel.GetBindTransformsAttr().Set(Vt.Matrix4dArray.FromNumpy(m))
    stage.GetRootLayer().Save()
    token = str(skel.GetJointsAttr().Get()[6])
    one_line(capsys, ["rig", str(src), "-o", str(tree["out"] / "r.usda")], str(src),
             f"joint {token} (index_mp) rest transform translation out of range")
