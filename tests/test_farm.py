"""The farm bake (usdhand.farm): frame ranges baked into value clips, in this process or on
a Dask LocalCluster of two worker processes (loopback, no dashboard), stitched into a clip
set that reads back, at every frame and between frames, the same float32 bits as the
single-process bake; a killed worker, a failed task, a rerun, several inputs, bad arguments."""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd

import usdhand
from usdhand.cli import main
from usdhand.farm import bake as farm_bake
from usdhand.farm import chunks, cluster, job
from usdhand.farm.cluster import FarmError
from usdhand.samplehand.hand import make_sample_hand
from usdhand.usd import stage as stage_module

pytestmark = pytest.mark.filterwarnings("ignore:.*outside its limits:UserWarning")


def cli(args: list[str]) -> int:
    """``usdhand ARGS``'s exit code (argparse's own errors exit through SystemExit)."""
    try:
        return main(args)
    except SystemExit as exc:
        return int(exc.code)


def one_line(capsys, rc: int, *words: str) -> str:
    """The CLI exited 2 with one line on stderr naming ``words``."""
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def assert_same_samples(plain: Path, farm: Path, between: bool = True) -> int:
    """Every animated attribute of the plain bake reads the same bits from ``farm`` at each of
    its frames (and halfway between frames); returns how many attributes were compared."""
    a, b = Usd.Stage.Open(str(plain)), Usd.Stage.Open(str(farm))
    compared = 0
    for prim in a.Traverse():
        for attr in prim.GetAttributes():
            times = attr.GetTimeSamples()
            if not times:
                continue
            qa = Usd.AttributeQuery(attr)
            qb = Usd.AttributeQuery(b.GetAttributeAtPath(attr.GetPath()))
            probes = list(times) + ([t + 0.5 for t in times[:-1]] if between else [])
            for t in probes:
                x, y = qa.Get(t), qb.Get(t)
                assert y is not None, (attr.GetPath(), t)
                x, y = np.asarray(x), np.asarray(y)
                assert x.dtype == y.dtype == np.float32, attr.GetPath()
                assert np.array_equal(x, y), (str(attr.GetPath()), t)
            compared += 1
    assert compared >= 3
    return compared


def _hand(folder: Path, vertices: int, frames: str, preset: str = "wave") -> Path:
    usdhand.write_sample(make_sample_hand(vertices, "right"), str(folder / "hand.usdc"))
    usdhand.rig_file(str(folder / "hand.usdc"), str(folder / "rig.usdc"))
    usdhand.animate_file(str(folder / "rig.usdc"), preset, str(folder / "anim.usdc"),
                         frames=frames)
    return folder / "anim.usdc"


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> tuple[Path, Path]:
    """A 1,500-vertex hand waving over 70 frames, and its plain bake."""
    d = tmp_path_factory.mktemp("farm")
    anim = _hand(d, 1500, "1:70")
    usdhand.bake(str(anim), str(d / "plain.usdc"))
    return anim, d / "plain.usdc"


@pytest.fixture(scope="module")
def client():
    """Two worker processes on the loopback host, one thread each, no dashboards."""
    distributed = pytest.importorskip("distributed")
    with pytest.MonkeyPatch.context() as mp:
        # the scheduler's threads run in this process: the crate probe of every stage opened
        # meanwhile runs in a fresh interpreter, not a fork of a threaded process (the farm
        # bake itself opens its inputs before it starts a cluster's threads)
        mp.setattr(stage_module, "_probe_forked", stage_module._probe_spawned)
        yield from _cluster(distributed)


def _cluster(distributed):
    lc = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None,
                                  worker_dashboard_address=None, silence_logs=40)
    with distributed.Client(lc) as c:
        yield c
    lc.close()


def test_chunks_read_back_as_the_plain_bake(small, tmp_path):
    """20-frame ranges (not a multiple of the 16-frame batch) baked here, one after the
    other: the clip set reads the plain bake's bits, mesh and guides, between frames too."""
    anim, plain = small
    out = tmp_path / "OUT.usda"
    (report,) = farm_bake(str(anim), str(out), chunk_frames=20)
    assert report.chunks == 4 and report.kept == 0 and report.frames == 70
    assert assert_same_samples(plain, out) >= 9  # mesh points, normals, extent; the guides'
    clips = sorted(p.name for p in (tmp_path / "OUT.clips").iterdir())
    assert clips == ["frames.1_20.usdc", "frames.21_40.usdc", "frames.41_60.usdc",
                     "frames.61_70.usdc"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "OUT.clips", "OUT.manifest.usda", "OUT.topology.usda", "OUT.usda"]
    layer = Sdf.Layer.FindOrOpen(str(tmp_path / "OUT.clips" / "frames.21_40.usdc"))
    assert (layer.startTimeCode, layer.endTimeCode) == (21, 40)
    assert not layer.subLayerPaths
    assert layer.customLayerData[chunks.KEY_FIELD]["frames"] == "21:40"
    result = Sdf.Layer.FindOrOpen(str(out))
    assert list(result.subLayerPaths) == ["./OUT.topology.usda", "./anim.usdc"] or \
        os.path.basename(result.subLayerPaths[1]) == "anim.usdc"
    assert (result.startTimeCode, result.endTimeCode) == (1, 70)
    clip_set = result.GetPrimAtPath("/Hand").GetInfo("clips")["default"]
    assert [p.path for p in clip_set["assetPaths"]][0] == "./OUT.clips/frames.1_20.usdc"
    assert list(clip_set["active"]) == [(1, 0), (21, 1), (41, 2), (61, 3)]
    stage = Usd.Stage.Open(str(out))  # the mesh's skeleton binding is blocked, as in a bake
    assert not stage.GetPrimAtPath("/Hand/SampleHand").GetRelationship(
        "skel:skeleton").GetTargets()


def test_flatten_writes_one_plain_layer(small, tmp_path):
    anim, plain = small
    out = tmp_path / "flat.usdc"
    farm_bake(str(anim), str(out), chunk_frames=32, flatten=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flat.usdc"]
    assert not Sdf.Layer.FindOrOpen(str(out)).GetPrimAtPath("/Hand").GetInfo("clips")
    assert assert_same_samples(plain, out) >= 9


def test_cluster_bake_is_the_plain_bake(small, client, tmp_path):
    """On two worker processes, 16- and 25-frame ranges: the same bits; each worker read the
    input once."""
    anim, plain = small
    for size in (16, 25):
        out = tmp_path / f"c{size}.usda"
        (report,) = farm_bake(str(anim), str(out), chunk_frames=size, client=client)
        assert report.chunks == -(-70 // size)
        assert assert_same_samples(plain, out) >= 9
        assert len({t.pid for t in report.tasks}) <= 2


def test_a_failed_range_fails_the_bake_and_a_rerun_resumes(small, tmp_path, monkeypatch,
                                                           capsys):
    """A task that fails for good: one line naming the frame range, exit 2, no output; the
    other ranges are complete, and the same command again bakes only the missing one."""
    anim, plain = small
    out = tmp_path / "OUT.usda"
    real = chunks.bake_chunk

    def failing(chunk):
        if chunk.lo == 20:
            raise OSError(f"{chunk.path}: disk on fire")
        return real(chunk)

    monkeypatch.setattr(job, "bake_chunk", failing)
    rc = cli(["bake", str(anim), "-o", str(out), "--chunk-frames", "20"])
    line = one_line(capsys, rc, "frames 21-40 failed", "disk on fire", f"no {out} written")
    assert "OUT.clips" in line
    assert not out.exists() and not (tmp_path / "OUT.manifest.usda").exists()
    assert len(list((tmp_path / "OUT.clips").iterdir())) == 3
    monkeypatch.setattr(job, "bake_chunk", real)
    done: list = []
    monkeypatch.setattr(job, "bake_chunk", lambda c: done.append(c.lo) or real(c))
    rc = cli(["bake", str(anim), "-o", str(out), "--chunk-frames", "20"])
    assert rc == 0, capsys.readouterr().err
    assert "3 kept from an earlier run" in capsys.readouterr().out
    assert done == [20]
    assert_same_samples(plain, out, between=False)


def test_a_changed_input_or_chunk_size_is_baked_again(small, tmp_path):
    """The content key: other frames, another stack, other chunk sizes are not reused; clip
    layers no clip set names any more are removed."""
    anim, _ = small
    out = tmp_path / "OUT.usda"
    farm_bake(str(anim), str(out), chunk_frames=35)
    (again,) = farm_bake(str(anim), str(out), chunk_frames=35)
    assert again.kept == 2 and not again.tasks
    (other,) = farm_bake(str(anim), str(out), chunk_frames=35, frames="2:70")
    assert other.kept == 0
    (stack,) = farm_bake(str(anim), str(out), chunk_frames=35,
                         deformers=["sweep", "palm"])
    assert stack.kept == 0
    farm_bake(str(anim), str(out), chunk_frames=50)
    assert sorted(p.name for p in (tmp_path / "OUT.clips").iterdir()) == [
        "frames.1_50.usdc", "frames.51_70.usdc"]


def test_a_killed_worker_is_replaced_and_the_result_is_identical(tmp_path_factory, client):
    """SIGKILL of a worker process while it bakes: Dask runs its range again elsewhere, and
    the clip set is still the plain bake's, with no temporary left behind."""
    d = tmp_path_factory.mktemp("killed")
    anim = _hand(d, 1500, "1:400")
    usdhand.bake(str(anim), str(d / "plain.usdc"))
    out = d / "OUT.usda"
    pids = list(client.run(os.getpid).values())
    result: dict = {}

    def run() -> None:
        try:
            result["report"] = farm_bake(str(anim), str(out), chunk_frames=10,
                                         client=client)
        except BaseException as exc:  # noqa: BLE001 - re-raised below
            result["error"] = exc

    thread = threading.Thread(target=run)
    thread.start()
    folder = d / "OUT.clips"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (
            folder.is_dir() and any(n.endswith(".usdc") and not n.startswith(".")
                                    for n in os.listdir(folder))):
        time.sleep(0.01)
    written = len(os.listdir(folder))
    os.kill(pids[0], signal.SIGKILL)
    thread.join(300)
    assert "error" not in result, repr(result.get("error"))
    assert written < 40  # killed during the bake
    assert assert_same_samples(d / "plain.usdc", out, between=False)
    left = sorted(os.listdir(folder))
    assert left == [p.name for p in chunks.clip_files(folder)] and len(left) == 40, left


def test_several_inputs_as_one_set_of_tasks(small, client, tmp_path):
    """Two inputs, chunked and whole: one output each in --outdir, each its own plain bake."""
    anim, plain = small
    d = anim.parent
    fist = d / "fist.usdc"
    if not fist.exists():
        usdhand.animate_file(str(d / "rig.usdc"), "fist", str(fist), frames="1:40")
        usdhand.bake(str(fist), str(d / "fist_plain.usdc"))
    reports = farm_bake([str(anim), str(fist)], outdir=str(tmp_path), chunk_frames=16,
                        client=client)
    assert [r.output.name for r in reports] == ["anim.baked.usda", "fist.baked.usda"]
    assert_same_samples(plain, tmp_path / "anim.baked.usda", between=False)
    assert_same_samples(d / "fist_plain.usdc", tmp_path / "fist.baked.usda", between=False)
    whole = tmp_path / "whole"
    whole.mkdir()
    reports = farm_bake([str(anim), str(fist)], outdir=str(whole), client=client)
    assert sorted(p.name for p in whole.iterdir()) == ["anim.baked.usdc", "fist.baked.usdc"]
    assert_same_samples(plain, whole / "anim.baked.usdc", between=False)


def test_bad_arguments_are_one_line(small, tmp_path, capsys, monkeypatch):
    anim, _ = small
    out = str(tmp_path / "OUT.usda")
    one_line(capsys, cli(["bake", str(anim), "-o", out, "--chunk-frames", "0"]),
             "--chunk-frames", "at least 1")
    one_line(capsys, cli(["bake", str(anim), "-o", out, "--cluster", "nowhere"]),
             "--cluster nowhere")
    one_line(capsys, cli(["bake", str(anim), "-o", out, "--cluster", "local:0"]),
             "local:WORKERS")
    one_line(capsys, cli(["bake", str(anim), "-o", out, "--flatten"]), "--chunk-frames")
    one_line(capsys, cli(["bake", str(anim), str(anim), "-o", out]), "--outdir")
    one_line(capsys, cli(["bake", str(anim), str(anim), "--outdir", str(tmp_path)]),
             "both be baked to")
    foreign = tmp_path / "OUT.clips"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    one_line(capsys, cli(["bake", str(anim), "-o", out, "--chunk-frames", "10"]),
             str(foreign), "notes.txt", "did not write")
    assert sorted(os.listdir(foreign)) == ["notes.txt"] and not Path(out).exists()
    pytest.importorskip("distributed")
    import socket

    with socket.socket() as s:  # a free loopback port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT", 1.0)
    one_line(capsys, cli(["bake", str(anim), "-o", str(tmp_path / "b.usda"), "--chunk-frames",
                           "10", "--cluster", f"tcp://127.0.0.1:{port}"]),
             f"tcp://127.0.0.1:{port}", "no Dask scheduler answers", "after 1 s")
    assert not (tmp_path / "b.usda").exists()


def test_without_dask_cluster_says_how_to_install(small, tmp_path, capsys, monkeypatch):
    anim, _ = small
    monkeypatch.setitem(sys.modules, "distributed", None)  # import fails
    one_line(capsys, cli(["bake", str(anim), "-o", str(tmp_path / "o.usda"), "--chunk-frames",
                           "10", "--cluster", "local:2"]), "pip install 'usdhand[farm]'")
    with pytest.raises(FarmError, match="usdhand"):
        farm_bake(str(anim), str(tmp_path / "o.usda"), chunk_frames=10, cluster="local")


def test_2400_frames_on_two_workers(sample_asset, client, tmp_path_factory):
    """The 7,500-vertex sample hand, 2,400 frames (the compiled kernels when installed),
    300-frame ranges on local:2: bit-identical at every frame."""
    d = tmp_path_factory.mktemp("long")
    usdhand.write_sample(sample_asset, str(d / "hand.usdc"))
    usdhand.rig_file(str(d / "hand.usdc"), str(d / "rig.usdc"))
    usdhand.animate_file(str(d / "rig.usdc"), "wave", str(d / "anim.usdc"),
                         frames="1:2400")
    usdhand.bake(str(d / "anim.usdc"), str(d / "plain.usdc"))
    (report,) = farm_bake(str(d / "anim.usdc"), str(d / "OUT.usda"), chunk_frames=300,
                          client=client)
    assert report.chunks == 8 and report.frames == 2400
    assert_same_samples(d / "plain.usdc", d / "OUT.usda", between=False)


def test_the_real_hand_on_two_workers(shared_glb_path, client, tmp_path_factory):
    """The real (glTF) hand, rigged and animated over 2,400 frames: the same bits."""
    d = tmp_path_factory.mktemp("realfarm")
    usdhand.rig_file(str(shared_glb_path), str(d / "rig.usdc"))
    usdhand.animate_file(str(d / "rig.usdc"), "wave", str(d / "anim.usdc"),
                         frames="1:2400")
    usdhand.bake(str(d / "anim.usdc"), str(d / "plain.usdc"))
    farm_bake(str(d / "anim.usdc"), str(d / "OUT.usda"), chunk_frames=300, client=client)
    assert_same_samples(d / "plain.usdc", d / "OUT.usda", between=False)


def test_the_command_on_a_local_cluster(small, tmp_path, capsys):
    """`usdhand bake IN -o OUT.usda --chunk-frames N --cluster local:2`, as typed."""
    anim, plain = small
    out = tmp_path / "OUT.usda"
    rc = cli(["bake", str(anim), "-o", str(out), "--chunk-frames", "35", "--cluster",
              "local:2"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert f"wrote {out}: 70 frames x" in captured.out and "2 clips in" in captured.out
    assert_same_samples(plain, out, between=False)


def test_a_worker_with_other_kernels_is_refused(small, tmp_path, monkeypatch):
    """Bits depend on the kernels: a task whose process would deform with others fails."""
    anim, _ = small
    monkeypatch.setattr(chunks, "bake_kernels", lambda src: "numba")
    with pytest.raises(FarmError, match="frames 1-35 failed.*numba kernels, the bake "
                       "usdhand .* with the numpy kernels") as info:
        farm_bake(str(anim), str(tmp_path / "OUT.usda"), chunk_frames=35)
    assert "1 more tasks failed" in str(info.value)
