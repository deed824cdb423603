"""The CLI's guards: outputs are regular files, frame ranges are bounded before
anything is allocated, a full disk is one line, a bug is exit 3 (not 2), a signal at any
moment (even one that pxr's module loader swallows) means exit 130 and no replaced output,
and neither numpy's RuntimeWarnings nor usd-core's raw stderr lines reach the user."""
from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import textwrap
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf

import usdhand
from usdhand.cli import main
from usdhand.diagnostics import LineFilter
from usdhand.errors import OutputError
from usdhand.fileio import interrupt
from usdhand.usd.stage import write_atomically

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("guards")
    f = {"hand": d / "hand.usda", "rigged": d / "rigged.usda", "anim": d / "anim.usda",
         "baked": d / "baked.usdc"}
    usdhand.write_sample(usdhand.make_sample_hand(1500, "right"), str(f["hand"]))
    usdhand.rig_file(str(f["hand"]), str(f["rigged"]))
    usdhand.animate_file(str(f["rigged"]), "fist", str(f["anim"]), frames="1:12")
    usdhand.bake(str(f["anim"]), str(f["baked"]))
    return f


def one_line(capsys, rc: int, code: int, verb: str, *words: str) -> str:
    """Assert exit ``code`` and one error line (warnings aside) holding ``words``."""
    err = capsys.readouterr().err
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("usdhand: warning:")]
    assert rc == code, err
    assert len(lines) == 1 and lines[0].startswith(f"usdhand {verb}: "), err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def no_temps(folder: Path) -> bool:
    return not [n for n in os.listdir(folder) if ".tmp." in n]


def run_cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PXR_WORK_THREAD_LIMIT"}
    env["PYTHONPATH"] = str(ROOT)
    return subprocess.run([sys.executable, "-m", "usdhand.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env=env, check=False)


# --- outputs are regular files -----------------------------------------------------------

def _verbs(f: dict[str, Path], out: Path) -> dict[str, list[str]]:
    """Every verb that writes a file, writing to ``out``."""
    return {
        "sample": ["sample", "--vertices", "1500", "-o", str(out)],
        "rig": ["rig", str(f["hand"]), "-o", str(out)],
        "animate": ["animate", str(f["rigged"]), "--preset", "fist", "-o", str(out)],
        "bake": ["bake", str(f["anim"]), "-o", str(out)],
        "creases": ["creases", str(f["rigged"]), "--template", str(out), "--size", "64"],
    }


def _make(kind: str, path: Path) -> None:
    if kind == "fifo":
        os.mkfifo(path)
    else:
        path.mkdir()


def _still(kind: str, path: Path) -> bool:
    mode = os.stat(path).st_mode
    return stat.S_ISFIFO(mode) if kind == "fifo" else stat.S_ISDIR(mode)


@pytest.mark.parametrize("kind", ["fifo", "folder"])
@pytest.mark.parametrize("verb", ["sample", "rig", "animate", "bake", "creases"])
def test_an_output_that_is_not_a_regular_file_is_refused(capsys, files, tmp_path, verb, kind):
    out = tmp_path / ("t.png" if verb == "creases" else "out.usda")
    _make(kind, out)
    rc = main(_verbs(files, out)[verb])
    what = "a FIFO" if kind == "fifo" else "a folder"
    one_line(capsys, rc, 2, verb, str(out), what, "not a regular file")
    assert _still(kind, out) and sorted(os.listdir(tmp_path)) == [out.name]


@pytest.mark.parametrize("kind", ["fifo", "folder"])
def test_render_compare_and_demo_refuse_a_non_file_output(capsys, files, tmp_path, kind):
    """render's images (checked before anything is drawn), compare --diff, demo's files."""
    frames = tmp_path / "frames"
    frames.mkdir()
    _make(kind, frames / "frame.0003.png")
    rc = main(["render", str(files["baked"]), "-o", str(frames), "--frames", "1:4"])
    one_line(capsys, rc, 2, "render", "frame.0003.png", "not a regular file")
    assert os.listdir(frames) == ["frame.0003.png"] and _still(kind, frames / "frame.0003.png")

    img = tmp_path / "a.png"
    assert main(["creases", str(files["rigged"]), "--template", str(img), "--size", "64"]) == 0
    capsys.readouterr()
    diff = tmp_path / "diff.png"
    _make(kind, diff)
    rc = main(["compare", str(img), str(img), "--diff", str(diff)])
    one_line(capsys, rc, 2, "compare", "diff.png", "not a regular file")
    assert _still(kind, diff)

    demo = tmp_path / "demo"
    demo.mkdir()
    _make(kind, demo / "hand_fist_baked.usdc")
    rc = main(["demo", "-o", str(demo), "--vertices", "1500"])
    one_line(capsys, rc, 2, "demo", "hand_fist_baked.usdc", "not a regular file")
    assert os.listdir(demo) == ["hand_fist_baked.usdc"]  # refused before any work


@pytest.mark.skipif(os.geteuid() != 0, reason="only root could replace /dev/null")
@pytest.mark.parametrize("verb", ["sample", "rig", "animate", "bake"])
def test_dev_null_stays_a_device(capsys, files, verb):
    before = os.stat("/dev/null")
    rc = main(_verbs(files, Path("/dev/null"))[verb])
    one_line(capsys, rc, 2, verb, "/dev/null", "a character device", "not a regular file")
    after = os.stat("/dev/null")
    assert stat.S_ISCHR(after.st_mode) and after.st_rdev == before.st_rdev
    assert after.st_ino == before.st_ino
    assert not [n for n in os.listdir("/dev") if n.startswith(".null.")]


def test_a_fifo_put_there_during_the_write_is_not_replaced(tmp_path):
    """The race: the output path was free when checked, a FIFO appears before the rename."""
    out = tmp_path / "o.usda"

    def write(tmp: str) -> None:
        Path(tmp).write_text("#usda 1.0\n")
        os.mkfifo(out)

    with pytest.raises(OutputError, match="is a FIFO"):
        write_atomically(out, write)
    assert stat.S_ISFIFO(os.stat(out).st_mode) and os.listdir(tmp_path) == ["o.usda"]


# --- bounded work --------------------------------------------------------------------------

def _with_range(src: Path, out: Path, start: float, end: float) -> Path:
    layer = Sdf.Layer.CreateNew(str(out))
    layer.subLayerPaths.append(str(src))
    layer.startTimeCode, layer.endTimeCode = start, end
    layer.Save()
    return out


def _peak_mb(call) -> tuple[object, float]:
    tracemalloc.start()
    try:
        result = call()
        return result, tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("start,end,frames", [(1, 1e8, "100,000,000"),
                                              (1, 1e15, "1,000,000,000,000,000"),
                                              (-1e8, 12, "100,000,013")])
@pytest.mark.parametrize("verb", ["bake", "render"])
def test_a_huge_stage_range_is_refused_before_allocating(capsys, files, tmp_path, start, end,
                                                         frames, verb):
    src = _with_range(files["anim"], tmp_path / "long.usda", start, end)
    out = tmp_path / ("o.usdc" if verb == "bake" else "frames")
    rc, peak = _peak_mb(lambda: main([verb, str(src), "-o", str(out)]))
    one_line(capsys, rc, 2, verb, "long.usda", "the stage's time range", f"{frames} frames",
             "more than the limit of 1,000,000", "--max-frames")
    assert peak < 200, f"{peak:.0f} MB traced: the range was allocated before the check"
    assert not out.exists()


def test_a_huge_range_of_pose_samples_is_refused(capsys, files, tmp_path):
    """No authored time range: the range is the pose samples' (here 1 to 1e8)."""
    from pxr import Usd, Vt

    src = tmp_path / "far.usda"
    layer = Sdf.Layer.CreateNew(str(src))
    layer.subLayerPaths.append(str(files["anim"]))
    stage = Usd.Stage.Open(layer)
    attr = stage.GetPrimAtPath("/Hand/SampleHand").GetAttribute("hand:pose:angles")
    fist = Vt.FloatArray(list(attr.Get(12.0)))
    for t in (1.0, 1e8):  # the strongest layer's samples are all the samples
        attr.Set(fist, t)
    layer.Save()
    rc = main(["bake", str(src), "-o", str(tmp_path / "o.usdc")])
    one_line(capsys, rc, 2, "bake", "far.usda: the time range of /Hand/SampleHand's pose "
             "samples 1:100000000 is 100,000,000 frames", "--max-frames")


@pytest.mark.parametrize("spec,frames", [("1:100000000", "100,000,000"),
                                         ("1:1e15", "1,000,000,000,000,000")])
def test_a_huge_animate_range_is_refused(capsys, files, tmp_path, spec, frames):
    out = tmp_path / "o.usda"
    rc, peak = _peak_mb(lambda: main(["animate", str(files["rigged"]), "--preset", "fist",
                                      "-o", str(out), "--frames", spec]))
    one_line(capsys, rc, 2, "animate", "rigged.usda", "--frames", f"{frames} frames",
             "--max-frames")
    assert peak < 200 and not out.exists()


def test_max_frames_sets_the_limit(capsys, files, tmp_path):
    out = tmp_path / "o.usdc"
    rc = main(["bake", str(files["anim"]), "-o", str(out), "--max-frames", "5"])
    one_line(capsys, rc, 2, "bake", "anim.usda: the stage's time range 1:12 is 12 frames",
             "more than the limit of 5")
    rc = main(["bake", str(files["anim"]), "-o", str(out), "--frames", "2:6", "--max-frames", "5"])
    assert rc == 0 and out.exists()
    rc = main(["animate", str(files["rigged"]), "--preset", "fist", "-o", str(tmp_path / "a.usda"),
               "--frames", "1:6", "--max-frames", "5"])
    one_line(capsys, rc, 2, "animate", "--frames 1:6 is 6 frames", "more than the limit of 5")
    with pytest.raises(SystemExit) as e:
        main(["bake", str(files["anim"]), "-o", str(out), "--max-frames", "0"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--max-frames" in err[0] and "must be at least 1" in err[0]


# --- one line for every failure: a full disk, a failed save, a bug ----------------------

@pytest.fixture
def small_disk(tmp_path):
    """A 256 KiB tmpfs mounted in tmp_path (root only, where mounting is allowed)."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)],
                       capture_output=True, text=True, check=False)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


@pytest.mark.parametrize("verb,name", [("bake", "o.usdc"), ("bake", "o.usda"),
                                       ("rig", "o.usda"), ("animate", "o.usda")])
def test_a_full_disk_is_one_line(capsys, files, small_disk, verb, name):
    out = small_disk / name
    out.write_bytes(b"previous")
    args = {"bake": ["bake", str(files["anim"]), "-o", str(out)],
            "rig": ["rig", str(files["hand"]), "-o", str(out)],
            "animate": ["animate", str(files["rigged"]), "--preset", "fist", "-o", str(out),
                        "--frames", "1:2000"]}[verb]
    rc = main(args)
    line = one_line(capsys, rc, 2, verb, str(out), "no space left on device", str(small_disk),
                    "tmpfs", "free of 256.0 KiB", "(removed)")
    assert "device 0:" in line
    assert out.read_bytes() == b"previous" and os.listdir(small_disk) == [name]


def test_a_failed_usd_write_names_the_output(tmp_path):
    from pxr import Tf

    out = tmp_path / "o.usda"

    def write(tmp: str) -> None:
        Tf.RaiseRuntimeError("the writer failed")

    with pytest.raises(OutputError, match=r"o\.usda: cannot write: .*the writer failed"):
        write_atomically(out, write)
    assert os.listdir(tmp_path) == []


def test_a_bug_is_exit_3_not_2(capsys, files, tmp_path):
    """A deformer stage that fails with a plain exception (a bug, not the user's input)."""
    from usdhand.stages.base import Deformer
    from usdhand.stages.registry import _registry, register

    class Broken(Deformer):
        name = "brokenForTest"

        def deform(self, batch):
            return np.zeros(3)[[5]]  # IndexError

    register("brokenForTest", Broken)
    try:
        out = tmp_path / "o.usdc"
        rc = main(["bake", str(files["anim"]), "-o", str(out), "--deformers",
                   "sweep,brokenForTest"])
        line = one_line(capsys, rc, 3, "bake", "internal error", "IndexError",
                        "a bug in usdhand", "rerun with --debug")
        assert not out.exists() and no_temps(tmp_path), line
        rc = main(["--debug", "bake", str(files["anim"]), "-o", str(out), "--deformers",
                   "sweep,brokenForTest"])
        assert rc == 3 and "Traceback" in capsys.readouterr().err
    finally:
        _registry.pop("brokenForTest", None)


def test_usage_errors_are_one_line(capsys):
    with pytest.raises(SystemExit) as e:
        main(["bake"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["usdhand bake: error: the following arguments are required: input, "
                   "-o/--output (see `usdhand bake --help`)"]


# --- signals --------------------------------------------------------------------------------

def test_a_swallowed_signal_still_stops_the_bake(capsys, files, tmp_path, monkeypatch):
    """pxr's module loader catches what Python raises inside it, KeyboardInterrupt included;
    here a SIGTERM is swallowed the same way in the middle of the verb. The bake still ends
    with 130 and leaves the previous output."""
    import usdhand.usd.bake as bake_mod

    out = tmp_path / "o.usdc"
    out.write_bytes(b"previous")
    real = bake_mod.parse_frames

    def swallowing(*args, **kw):
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # the handler runs here and raises
        except KeyboardInterrupt:
            pass  # what pxr's loader does with it
        return real(*args, **kw)

    monkeypatch.setattr(bake_mod, "parse_frames", swallowing)
    assert main(["bake", str(files["anim"]), "-o", str(out)]) == 130
    assert capsys.readouterr().err.strip() == "usdhand bake: interrupted; no output written"
    assert out.read_bytes() == b"previous" and sorted(os.listdir(tmp_path)) == ["o.usdc"]
    assert interrupt.received() is None  # forgotten once main() is done
    monkeypatch.setattr(bake_mod, "parse_frames", real)
    assert main(["bake", str(files["anim"]), "-o", str(out)]) == 0


SELF_TERM_ON_PXR_IMPORT = """
import os, signal, sys
from usdhand.cli import main
class SelfTerm:
    '''Send SIGTERM to this process the first time a pxr module not yet loaded is imported
    once main() runs (inside the import machinery, where pxr's loader may swallow it).'''
    armed = False
    def find_spec(self, name, path=None, target=None):
        if SelfTerm.armed and name.startswith("pxr.") and name not in sys.modules:
            SelfTerm.armed = False
            os.kill(os.getpid(), signal.SIGTERM)
        return None
sys.meta_path.insert(0, SelfTerm())
import usdhand.fileio.interrupt as it
_install = it.install
def install():
    prev = _install()
    SelfTerm.armed = True
    return prev
it.install = install
sys.exit(main(sys.argv[1:]))
"""


def test_sigterm_inside_a_pxr_import_means_130_and_no_output(files, tmp_path):
    out = tmp_path / "o.usdc"
    out.write_bytes(b"previous")
    env = {k: v for k, v in os.environ.items() if k != "PXR_WORK_THREAD_LIMIT"}
    env["PYTHONPATH"] = str(ROOT)
    r = subprocess.run([sys.executable, "-c", SELF_TERM_ON_PXR_IMPORT, "bake",
                        str(files["anim"]), "-o", str(out)], capture_output=True, text=True,
                       env=env, timeout=300, check=False)
    assert r.returncode == 130, r.stderr
    assert r.stderr.strip().splitlines() == ["usdhand bake: interrupted; no output written"]
    assert out.read_bytes() == b"previous" and sorted(os.listdir(tmp_path)) == ["o.usdc"]


@pytest.fixture(scope="module")
def long_anim(files, tmp_path_factory) -> Path:
    """200 frames: a bake that lasts well past the last signal of the sweep."""
    out = tmp_path_factory.mktemp("long") / "anim.usda"
    usdhand.animate_file(str(files["rigged"]), "fist", str(out), frames="1:200")
    return out


DELAYS = (0.05, 0.15, 0.25, 0.35, 0.45, 0.55, 0.7, 0.9, 1.2)
INTERRUPTED = {130, -signal.SIGTERM} | ({-signal.SIGINT} if sys.version_info >= (3, 12) else set())
"""Exit 130; or death by the SIGTERM itself (it came before main() installed its handlers);
on CPython 3.12+ also death by SIGINT (see
:func:`usdhand.fileio.interrupt.forget_unhandled_mark`)."""


def test_sigterm_at_start_up_never_replaces_the_output(long_anim, tmp_path):
    """SIGTERM sent 0.05 to 1.2 s after ``usdhand bake`` started (landings in pxr's import
    were seen at 0.35-0.5 s; a loaded machine shifts them later). Whatever the signal
    interrupted, if the output was still the previous one when the signal was sent, it must
    still be the previous one at the end, with exit 130 (or death by the signal itself,
    before main() ran) and no temporary file; only a bake that had already renamed its
    output may exit 0 (or end by the signal, sent during its exit). (A signal often lands in
    code that scipy or pxr runs through ``exec``: CPython then marks the interrupt unhandled
    and would end the process by SIGINT, -2, instead of 130.)"""
    env = {k: v for k, v in os.environ.items() if k != "PXR_WORK_THREAD_LIMIT"}
    env["PYTHONPATH"] = str(ROOT)
    outcomes = []
    for delay in DELAYS:
        out = tmp_path / "o.usdc"
        out.write_bytes(b"previous")
        previous = os.stat(out)
        proc = subprocess.Popen([sys.executable, "-m", "usdhand.cli", "bake", str(long_anim),
                                 "-o", str(out)], stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, env=env, text=True)
        time.sleep(delay)
        now = os.stat(out)
        replaced_before = (now.st_ino, now.st_size) != (previous.st_ino, previous.st_size)
        proc.send_signal(signal.SIGTERM)
        err = proc.communicate(timeout=300)[1]
        rc = proc.returncode
        outcomes.append((delay, rc))
        if replaced_before:  # the bake had renamed its output: a signal during its exit
            # (after main() restored the default handlers) may still end it as SIGTERM
            assert rc in (0, 130, -signal.SIGTERM), err
            continue
        assert rc in INTERRUPTED, (delay, rc, err)
        assert out.read_bytes() == b"previous", (delay, rc, err)
        assert no_temps(tmp_path), os.listdir(tmp_path)
        if rc == 130:  # "usdhand:" alone when the signal came before the verb was parsed
            assert err.strip() in ("usdhand bake: interrupted; no output written",
                                   "usdhand: interrupted; no output written"), err
    assert any(rc == 130 for _, rc in outcomes), outcomes


# --- what reaches stderr -------------------------------------------------------------------

def test_numpy_runtime_warnings_do_not_leak(capsys, files, tmp_path, monkeypatch):
    import usdhand.usd.authoring as authoring

    real = authoring.preset_angles

    def noisy(*args, **kw):
        np.divide(np.ones(2), np.zeros(2))  # numpy's RuntimeWarning: divide by zero
        return real(*args, **kw)

    monkeypatch.setattr(authoring, "preset_angles", noisy)
    rc = main(["animate", str(files["rigged"]), "--preset", "fist", "-o",
               str(tmp_path / "a.usda"), "--frames", "1:4"])
    err = capsys.readouterr().err
    assert rc == 0 and "divide" not in err and "warning" not in err, err


def _layer(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text).lstrip())
    return path


@pytest.mark.parametrize("case", ["cycle", "reference"])
def test_usd_composition_warnings_are_one_usdhand_line(files, tmp_path, case):
    if case == "cycle":
        src = _layer(tmp_path / "a.usda", f"""
            #usda 1.0
            (
                subLayers = [@./b.usda@, @{files['anim']}@]
            )
            """)
        _layer(tmp_path / "b.usda", """
            #usda 1.0
            (
                subLayers = [@./a.usda@]
            )
            """)
        words = ["has cycles", "b.usda"]
    else:
        src = _layer(tmp_path / "a.usda", f"""
            #usda 1.0
            (
                subLayers = [@{files['anim']}@]
            )
            def Xform "Extra" (
                references = @./nothere.usda@
            )
            {{
            }}
            """)
        words = ["Could not open asset", "nothere.usda", "a.usda"]
    for args in (["bake", str(src), "-o", str(tmp_path / "o.usdc")], ["info", str(src)]):
        r = run_cli(*args)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 0, r.stderr
        assert len(lines) == 1 and lines[0].startswith("usdhand: warning: usd-core: "), r.stderr
        assert "@" not in lines[0] and "instantiating stage" not in lines[0]
        for w in words:
            assert w in lines[0], (w, lines[0])


RAW_NOISE = """
import os, sys
from pxr import Tf
import usdhand.usd.bake as bake_mod
real = bake_mod.parse_frames
def noisy(*a, **k):
    os.write(2, b"failed call to posix_madvise(4096, 8192)ret=22, errno=22 'Invalid argument'\\n")
    sys.stderr.write("TypeError: No to_python (by-value) converter found for C++ type: X\\n")
    Tf.Warn("a diagnostic from usd-core")
    Tf.Warn("a diagnostic from usd-core")
    return real(*a, **k)
bake_mod.parse_frames = noisy
from usdhand.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_raw_usd_core_lines_do_not_leak(files, tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "PXR_WORK_THREAD_LIMIT"}
    env["PYTHONPATH"] = str(ROOT)
    r = subprocess.run([sys.executable, "-c", RAW_NOISE, "bake", str(files["anim"]), "-o",
                        str(tmp_path / "o.usdc")], capture_output=True, text=True, env=env,
                       timeout=300, check=False)
    assert r.returncode == 0, r.stderr
    assert r.stderr.strip().splitlines() == [
        "usdhand: warning: usd-core: a diagnostic from usd-core"], r.stderr


def test_the_line_filter_passes_what_is_not_usd_cores():
    out: list[str] = []
    f = LineFilter(out.append, set())
    f.feed("\rbaking: 3/12 frames")  # progress: no newline, passed at once
    assert out == ["\rbaking: 3/12 frames"]
    f.feed("\nusdhand: warning: mine\nWarn")
    assert out[-1] == "usdhand: warning: mine\n"  # "Warn" is held: it may be usd-core's
    f.feed("ing: in _ReportErrors at line 1 of x.cpp -- In </A>: @/x.usda@ missing. "
           "(instantiating stage on stage @/y.usda@ <0x7f00>)\n  Traceback-ish rest\n")
    f.feed("Warnings are fine\n")
    assert out[-2:] == ["usdhand: warning: usd-core: In </A>: /x.usda missing.\n",
                        "Warnings are fine\n"]
    f.feed("TypeError: No to_python (by-value) converter found for C++ type: X\n"
           "failed call to posix_madvise(1, 2)ret=22\n\rbaking: 4/12 frames")
    assert out[-1] == "\rbaking: 4/12 frames"  # the noise dropped, progress not held
    n = len(out)
    f.feed("\nWarning: in f at line 1 of x.cpp -- In </A>: @/x.usda@ missing.\n")
    assert len(out) == n + 1  # the same diagnostic again is not repeated
