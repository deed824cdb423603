"""The crate probe of :func:`usdhand.usd.stage.open_stage`: ONE child reads the root and every
crate sublayer (recursively) before this process opens any of them; a crash or a hang of the
reader on any of those files becomes one line naming the input; text layers are not probed.

A damaged file that really crashes usd-core is not reproducible here, so the child is made to
crash (or hang) on one chosen file, as usd-core would on a damaged one."""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest
from pxr import Sdf

import usdhand.usd.stage as stage_mod
from usdhand.cli import main


def _chain(folder: Path, exts: tuple[str, ...]) -> list[Path]:
    """Layers l0 -> l1 -> ... (each sublayers the next), one prim with an attribute each."""
    paths = [folder / f"l{i}.{ext}" for i, ext in enumerate(exts)]
    for i, p in reversed(list(enumerate(paths))):
        layer = Sdf.Layer.CreateAnonymous(f".{exts[i]}")
        prim = Sdf.CreatePrimInLayer(layer, f"/P{i}")
        prim.specifier = Sdf.SpecifierDef
        Sdf.AttributeSpec(prim, "x", Sdf.ValueTypeNames.Float).default = float(i)
        if i + 1 < len(paths):
            layer.subLayerPaths.append(paths[i + 1].name)
        assert layer.Export(str(p))
    return paths


@pytest.fixture
def count_probes(monkeypatch) -> list[list[str]]:
    """The path lists of every probe child started (and the files each read, appended)."""
    calls: list[list[str]] = []
    real = stage_mod._probe_forked

    def counted(paths):
        calls.append(list(paths))
        status, read = real(paths)
        calls[-1].append(sorted(read))
        return status, read

    monkeypatch.setattr(stage_mod, "_probe_forked", counted)
    return calls


def _crash_on(monkeypatch, victim: Path, how: str = "crash") -> None:
    real = stage_mod._read_stage

    def read(path):
        if os.path.realpath(path) == os.path.realpath(victim):
            if how == "hang":
                time.sleep(30)
            while how == "spin":  # a reader looping on a corrupted count
                pass
            os.kill(os.getpid(), signal.SIGSEGV)
        return real(path)

    monkeypatch.setattr(stage_mod, "_read_stage", read)


def test_one_probe_reads_the_crate_root_and_all_its_crate_sublayers(tmp_path, count_probes):
    paths = _chain(tmp_path, ("usdc", "usdc", "usda", "usdc"))
    stage = stage_mod.open_stage(paths[0])
    names = sorted(p.GetName() for p in stage.GetPseudoRoot().GetChildren())
    assert names == ["P0", "P1", "P2", "P3"]
    assert len(count_probes) == 1
    assert count_probes[0][-1] == sorted(os.path.realpath(p) for p in paths
                                         if p.suffix == ".usdc")


def test_text_root_probes_its_crate_sublayers_once_and_text_layers_never(tmp_path,
                                                                         count_probes):
    paths = _chain(tmp_path, ("usda", "usdc", "usdc"))
    stage_mod.open_stage(paths[0])
    assert len(count_probes) == 1 and count_probes[0][0] == str(paths[1])
    assert count_probes[0][-1] == sorted(os.path.realpath(p) for p in paths[1:])
    (tmp_path / "text").mkdir()
    stage_mod.open_stage(_chain(tmp_path / "text", ("usda", "usda"))[0])
    assert len(count_probes) == 1  # no probe for text layers


@pytest.mark.parametrize("exts", [("usdc", "usdc", "usdc"), ("usda", "usdc", "usdc"),
                                  ("usdc", "usda", "usdc")])
def test_a_reader_crash_on_a_crate_sublayer_is_one_line_naming_the_input(tmp_path, exts,
                                                                         monkeypatch, capsys):
    paths = _chain(tmp_path, exts)
    _crash_on(monkeypatch, paths[-1])
    with pytest.raises(stage_mod.UsdInputError) as err:
        stage_mod.open_stage(paths[0])
    assert str(err.value) == (f"{paths[0]}: corrupted USD file: usd-core's reader crashed "
                              "on it (SIGSEGV)")
    for p in paths:  # nothing of the damaged chain was opened in this process
        assert p.suffix == ".usda" or Sdf.Layer.Find(str(p)) is None
    assert main(["bake", str(paths[0]), "-o", str(tmp_path / "out.usdc")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and str(paths[0]) in lines[0] and "SIGSEGV" in lines[0]
    assert not (tmp_path / "out.usdc").exists()


def test_a_reader_that_hangs_on_a_sublayer_times_out(tmp_path, monkeypatch):
    paths = _chain(tmp_path, ("usdc", "usdc"))
    _crash_on(monkeypatch, paths[1], how="hang")
    monkeypatch.setattr(stage_mod, "PROBE_TIMEOUT", 0.5)
    with pytest.raises(stage_mod.UsdInputError, match=r"l0\.usdc: reading it did not finish "
                       r"in 0\.5 s \(a damaged \.usdc\?\)"):
        stage_mod.open_stage(paths[0])


def test_a_reader_that_loops_is_stopped_by_its_cpu_time(tmp_path, monkeypatch):
    """The probe's time is the child's CPU time (RLIMIT_CPU): a looping reader ends by
    SIGXCPU, not by the wall-clock backstop (which a loaded machine or a tracer needs), and
    is refused like a reader that ran out of time."""
    paths = _chain(tmp_path, ("usdc", "usdc"))
    _crash_on(monkeypatch, paths[1], how="spin")
    monkeypatch.setattr(stage_mod, "PROBE_TIMEOUT", 0.5)
    monkeypatch.setattr(stage_mod, "PROBE_WALL_FACTOR", 600.0)
    status, _ = stage_mod._probe_forked([str(paths[0])])
    assert status == signal.SIGXCPU
    with pytest.raises(stage_mod.UsdInputError, match=r"l0\.usdc: reading it did not finish "
                       r"in 0\.5 s \(a damaged \.usdc\?\)"):
        stage_mod.open_stage(paths[0])


def test_the_spawned_probe_reports_the_same_files(tmp_path):
    """The fallback where there is no fork: a fresh interpreter reads the same files."""
    paths = _chain(tmp_path, ("usdc", "usda", "usdc"))
    status, read = stage_mod._probe_spawned([str(paths[0])])
    assert status is None
    assert read == {os.path.realpath(paths[0]), os.path.realpath(paths[2])}
