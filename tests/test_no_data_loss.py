"""Nothing is lost: atomic outputs, untouched inputs, byte-identical re-bakes, and a real
``usdhand bake`` process killed mid-run (SIGINT, SIGTERM, SIGKILL).

How a kill is timed deterministically (no sleeps):

* *while deforming*: stderr is a pseudo-terminal, so the bake prints its progress
  ("baking: 16/2000 frames"); the signal is sent when the first progress line arrives, with
  about 2,000 frames still to go.
* *while writing*: the same CLI entry point runs with the atomic writer wrapped so that, after
  the temporary file is completely written and before it is renamed (the last moment anything
  can go wrong), it reports the temporary path and waits; the signal is sent then.

SIGINT and SIGTERM must leave the previous output byte-identical and no temporary file.
SIGKILL cannot be handled: it leaves a hidden ``.<name>.<pid>.<random>.tmp<ext>`` file that is
never at the output path (so it can never be mistaken for the output); the next write of the
same output removes it once that pid is gone.
"""
from __future__ import annotations

import os
import pty
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pxr import Usd

import usdhand
from usdhand.cli import main
from usdhand.fileio.atomic import remove_stale_temps, temp_prefix
from usdhand.usd.stage import write_atomically

FRAMES = 2000
TIMEOUT = 120.0


@pytest.fixture(scope="module")
def long_anim(tmp_path_factory) -> Path:
    """A 1,500-vertex rigged hand with a 2,000-frame fist animation."""
    d = tmp_path_factory.mktemp("long")
    usdhand.write_sample(usdhand.make_sample_hand(1500, "right"), str(d / "hand.usda"))
    usdhand.rig_file(str(d / "hand.usda"), str(d / "rigged.usda"))
    usdhand.animate_file(str(d / "rigged.usda"), "fist", str(d / "anim.usda"),
                         frames=f"1:{FRAMES}")
    return d / "anim.usda"


@pytest.fixture(scope="module")
def previous_output(long_anim, tmp_path_factory) -> bytes:
    """The bytes of a complete earlier bake (a short one), to put where the next goes."""
    out = tmp_path_factory.mktemp("prev") / "baked.usdc"
    assert main(["bake", str(long_anim), "-o", str(out), "--frames", "1:3"]) == 0
    return out.read_bytes()


PAUSE_IN_WRITE = """
import sys, time
import usdhand.usd.stage as st
_orig = st.write_atomically
def _paused(output, write):
    def w(tmp):
        write(tmp)
        sys.stderr.write(f"TEMP-WRITTEN {tmp}\\n"); sys.stderr.flush()
        for _ in range(6000):  # short sleeps: a handler left pending (the signal taken by
            time.sleep(0.1)    # another thread, e.g. USD's) runs within 0.1 s
    _orig(output, w)
st.write_atomically = _paused
import usdhand.usd.bake as bk
bk.write_atomically = _paused  # bake imports the writer by name
from usdhand.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _start_bake(args: list[str], pause_in_write: bool) -> tuple[subprocess.Popen, int]:
    """A bake process with stderr on a pseudo-terminal (so progress is printed)."""
    master, slave = pty.openpty()
    cmd = [sys.executable, "-c", PAUSE_IN_WRITE] if pause_in_write else \
        [sys.executable, "-m", "usdhand.cli"]
    # SIGINT back to its default: a test run started in the background of a shell ignores it,
    # and the child would inherit that
    proc = subprocess.Popen([*cmd, "bake", *args], stdout=subprocess.DEVNULL, stderr=slave,
                            stdin=subprocess.DEVNULL,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    os.close(slave)
    return proc, master


def _wait_for(master: int, pattern: str, proc: subprocess.Popen) -> str:
    """Read the pty until ``pattern`` appears; the text read so far."""
    text, deadline = "", time.monotonic() + TIMEOUT
    while time.monotonic() < deadline:
        ready, _, _ = select.select([master], [], [], 1.0)
        if ready:
            try:
                chunk = os.read(master, 4096).decode(errors="replace")
            except OSError:  # the child closed the pty
                chunk = ""
            text += chunk
            if re.search(pattern, text):
                return text
            if not chunk and proc.poll() is not None:
                break
    proc.kill()
    raise AssertionError(f"bake never printed {pattern!r}; it printed {text!r}")


def _temps(folder: Path, output: Path) -> list[str]:
    prefix, _ = temp_prefix(output)
    return sorted(n for n in os.listdir(folder) if n.startswith(prefix) and ".tmp." in n)


SIGNALS = [signal.SIGINT, signal.SIGTERM, signal.SIGKILL]


@pytest.mark.parametrize("phase", ["deforming", "writing"])
@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_killed_bake_leaves_the_previous_output(long_anim, previous_output, tmp_path, sig,
                                                phase):
    out = tmp_path / "baked.usdc"
    out.write_bytes(previous_output)
    inputs = {p: p.read_bytes() for p in long_anim.parent.iterdir()}
    frames = [] if phase == "deforming" else ["--frames", "1:100"]  # a short deformation
    proc, master = _start_bake([str(long_anim), "-o", str(out), *frames], phase == "writing")
    try:
        if phase == "deforming":
            seen = _wait_for(master, r"baking: (\d+)/(\d+) frames", proc)
            done, total = map(int, re.search(r"(\d+)/(\d+) frames", seen).groups())
            assert 0 < done < total == FRAMES
        else:
            seen = _wait_for(master, r"TEMP-WRITTEN (\S+)\r?\n", proc)
            tmp = Path(re.search(r"TEMP-WRITTEN (\S+)\r?\n", seen).group(1))
            assert tmp.parent == tmp_path and tmp.stat().st_size > len(previous_output)
        proc.send_signal(sig)
        rc = proc.wait(timeout=TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    assert rc == (-signal.SIGKILL if sig == signal.SIGKILL else 130)
    assert out.read_bytes() == previous_output  # the previous output, unchanged
    assert {p: p.read_bytes() for p in long_anim.parent.iterdir()} == inputs
    left = _temps(tmp_path, out)
    if sig != signal.SIGKILL:
        assert left == [] and sorted(os.listdir(tmp_path)) == ["baked.usdc"]
    else:
        # SIGKILL: a .usdc bake streams into its hidden temp from the first batch on, so the
        # temp (named for the dead pid, never the output's name) stays; the next write
        # removes it
        assert len(left) == 1 and left[0].startswith(f".baked.usdc.{proc.pid}.")
        if phase == "writing":
            assert left == [tmp.name]
        tmp = tmp_path / left[0]
        usd_scratch = tmp_path / f"{tmp.name}.Xy12Zq"  # as USD's crate writer would leave
        usd_scratch.write_bytes(b"partial")
        assert main(["bake", str(long_anim), "-o", str(out), "--frames", "1:2"]) == 0
        assert _temps(tmp_path, out) == []
        assert len(Usd.Stage.Open(str(out)).GetRootLayer().subLayerPaths) == 1


def test_killed_first_bake_leaves_no_output(long_anim, tmp_path):
    out = tmp_path / "baked.usdc"
    proc, master = _start_bake([str(long_anim), "-o", str(out)], False)
    try:
        _wait_for(master, r"baking: \d+/\d+ frames", proc)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=TIMEOUT) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    assert os.listdir(tmp_path) == []


def test_failed_write_removes_its_temp_file(tmp_path):
    out = tmp_path / "x.usda"
    out.write_text("previous")

    def fail(tmp: str) -> None:
        Path(tmp).write_text("partial")
        raise OSError("disk full")

    with pytest.raises(OSError):
        write_atomically(out, fail)
    assert out.read_text() == "previous" and os.listdir(tmp_path) == ["x.usda"]


def test_stale_temps_of_live_processes_are_kept(tmp_path):
    out = tmp_path / "x.usdc"
    prefix, suffix = temp_prefix(out)
    mine = tmp_path / f"{prefix}{os.getpid()}.abc{suffix}"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f"{prefix}{dead.pid}.abc{suffix}"
    other = tmp_path / ".y.usdc.1.abc.tmp.usdc"
    for p in (mine, stale, other):
        p.write_text("x")
    assert remove_stale_temps(out) == [stale]
    assert mine.exists() and other.exists() and not stale.exists()


def _bake_twice(src: Path, folder: Path, extra: list[str]) -> tuple[bytes, bytes]:
    a, b = folder / "a.usdc", folder / "b.usdc"
    assert main(["bake", str(src), "-o", str(a), *extra]) == 0
    assert main(["bake", str(src), "-o", str(b), *extra]) == 0
    return a.read_bytes(), b.read_bytes()


def test_baking_twice_is_byte_identical(long_anim, tmp_path):
    first, second = _bake_twice(long_anim, tmp_path, ["--frames", "1:40"])
    assert first == second and len(first) > 100_000


def test_rig_and_animate_twice_are_byte_identical(tmp_path):
    usdhand.write_sample(usdhand.make_sample_hand(1500, "left"), str(tmp_path / "h.usda"))
    outs = []
    for name in ("r1", "r2"):
        rigged = tmp_path / f"{name}.usda"
        usdhand.rig_file(str(tmp_path / "h.usda"), str(rigged))
        outs.append(rigged.read_bytes())
    assert outs[0] == outs[1]
    usdhand.animate_file(str(tmp_path / "r1.usda"), "grasp", str(tmp_path / "a1.usda"))
    usdhand.animate_file(str(tmp_path / "r1.usda"), "grasp", str(tmp_path / "a2.usda"))
    assert (tmp_path / "a1.usda").read_bytes() == (tmp_path / "a2.usda").read_bytes()


@pytest.mark.parametrize("verb", ["rig", "animate", "bake"])
def test_inputs_are_never_opened_for_writing(long_anim, tmp_path, verb):
    """Every file open of a verb, seen by strace (C++ and Python alike): the inputs are only
    ever opened read-only, and the output is only written through a temporary file."""
    strace = "/usr/bin/strace"
    if not os.path.exists(strace):
        pytest.skip("strace is not installed")
    folder = long_anim.parent
    src, ext, extra = {"rig": (folder / "hand.usda", "usda", []),
                       "animate": (folder / "rigged.usda", "usda", ["--preset", "fist"]),
                       "bake": (long_anim, "usdc", ["--frames", "1:20"])}[verb]
    out = tmp_path / f"out.{ext}"
    log = tmp_path / "strace.log"
    calls = "trace=open,openat,creat,truncate,rename,renameat,renameat2"
    r = subprocess.run([strace, "-f", "-e", calls, "-o", str(log), sys.executable, "-m",
                        "usdhand.cli", verb, str(src), "-o", str(out), *extra],
                       capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    inputs = [str(p) for p in folder.iterdir()]
    writes, renames = [], []
    for line in log.read_text().splitlines():
        m = re.search(r'open(?:at)?\((?:AT_FDCWD|\d+), "([^"]+)", ([A-Z_|]+)', line)
        if m and ("O_WRONLY" in m.group(2) or "O_RDWR" in m.group(2)):
            writes.append(m.group(1))
        if "rename" in line and str(tmp_path) in line:
            renames.append(line)
    opened = [line for line in log.read_text().splitlines() if f'"{src}"' in line]
    assert opened, "strace saw no open of the input"
    assert not [w for w in writes if w in inputs], writes
    out_writes = [w for w in writes if w.startswith(str(tmp_path)) and "strace" not in w]
    assert out_writes and all(Path(w).name.startswith(f".out.{ext}.") for w in out_writes)
    # (for .usdc, USD renames its own scratch file onto our temp first) we rename the temp
    # onto the output, last
    assert renames and f'"{out}"' in renames[-1]
    assert all(f'"{out}"' not in r for r in renames[:-1])
    assert re.search(rf'rename\("[^"]*/\.out\.{ext}\.\d+\.\w+\.tmp\.{ext}", "', renames[-1])
