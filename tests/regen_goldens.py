"""The golden images of tests/test_render.py, and the one command that regenerates them:

    .venv/bin/python tests/regen_goldens.py

Each case renders the 7,500-vertex right sample hand (``make_sample_hand(7500, "right")``
rigged with ``build_rig``, the conftest fixtures) at 256x256 with the same renderer as
``usdhand render`` (headless EGL): rest, the last frame of the fist and grasp presets, a
4-view turntable of the fist, and the fist with ``--color weights``, with ``--color palm``
and with ``--guides``.
``VERSIONS.txt`` beside the images records the GL renderer, Mesa and package versions, and
the anti-aliasing (the renderer's default sample count).

Regenerate only when a change is MEANT to change the pixels (a new default deformer stage,
lighting, material, camera), after looking at the new images; never to make a failing
test pass without knowing why.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

GOLDEN = Path(__file__).resolve().parent / "golden"
SIZE = (256, 256)
TURNTABLE = 4
VERTICES = 7500


def thresholds():
    """The golden comparison: idiff's per-pixel 0.004 and at most 0.1 % of the pixels over it.

    Measured: the code and packages that made the goldens, on another CPU (Intel with AVX-512
    -> AMD EPYC Zen 2), moved up to 0.04 % of the pixels over 0.004 (silhouette pixels;
    fist_guides, whose lines are one pixel wide), more than OpenImageIO's 0.02 %. Turning the
    index finger's bound theta by 0.05 rad moves 0.16 %, by 0.15 rad 0.57 %, and opening its
    PIP by 1 degree 1.1 %.
    """
    from usdhand.render.compare import Thresholds

    return Thresholds(fail=0.004, failpercent=0.1)


def pose(name: str) -> np.ndarray:
    """(1, 24) angles: ``rest`` or the last (fully posed) frame of a preset."""
    from usdhand.rig.presets import preset_angles
    from usdhand.rig.skeleton import DOF_NAMES

    if name == "rest":
        return np.zeros((1, len(DOF_NAMES)))
    return preset_angles(name, 24)[-1:]


def render_cases(asset, rig) -> dict[str, np.ndarray]:
    """Every golden case as (H, W, 3) uint8, keyed by its file stem."""
    from usdhand.deformers.stack import deform
    from usdhand.geometry.mesh import triangulate, weld
    from usdhand.render.colors import vertex_colors
    from usdhand.render.scene import AZIMUTH, Framing, HandRenderer
    from usdhand.render.source import rig_guides

    tris = triangulate(asset.face_counts, asset.face_indices)
    out = {}
    with HandRenderer(tris, SIZE, weld(rig.rest_points)[0]) as r:
        for name in ("rest", "fist", "grasp"):
            pts = deform(rig, pose(name))[0]
            r.set_hand(pts)
            out[name], _ = r.render(Framing.of(pts, asset.up_axis))
        fist_angles = pose("fist")
        fist = deform(rig, fist_angles)[0]
        framing = Framing.of(fist, asset.up_axis)
        r.set_hand(fist)
        for i in range(TURNTABLE):
            out[f"turntable.{i:03d}"], _ = r.render(framing, AZIMUTH + 360.0 * i / TURNTABLE)
        r.set_hand(fist, vertex_colors("weights", lambda: rig))
        out["fist_weights"], _ = r.render(framing)
        r.set_hand(fist, vertex_colors("palm", lambda: rig))
        out["fist_palm"], _ = r.render(framing)
        r.set_hand(fist)
        r.set_guides(rig_guides(rig, fist_angles)[0])
        out["fist_guides"], _ = r.render(framing)
    return out


def versions_text() -> str:
    from usdhand.render.gl import DEFAULT_SAMPLES, renderer_info

    info = renderer_info()
    info["cpu"] = _cpu()
    info["antialiasing"] = (f"{DEFAULT_SAMPLES}x multisampling" if DEFAULT_SAMPLES
                            else "1 sample per pixel + FXAA (usdhand.render.antialias)")
    return "".join(f"{k}: {v}\n" for k, v in info.items())


def _cpu() -> str:
    """The CPU model and its widest vector unit (llvmpipe compiles its shaders for it)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return "unknown"
    model = next((ln.split(":", 1)[1].strip() for ln in text.splitlines()
                  if ln.startswith("model name")), "unknown")
    flags = set(next((ln.split(":", 1)[1].split() for ln in text.splitlines()
                      if ln.startswith("flags")), []))
    simd = next((f for f in ("avx512f", "avx2", "avx", "sse4_2") if f in flags), "none")
    return f"{model} ({simd})"


def regenerate() -> None:
    import usdhand
    from usdhand.io.images import write_image

    asset = usdhand.make_sample_hand(VERTICES, "right")
    rig = usdhand.build_rig(asset)
    GOLDEN.mkdir(exist_ok=True)
    for name, rgb in render_cases(asset, rig).items():
        print(write_image(GOLDEN / f"{name}.png", rgb))
    (GOLDEN / "VERSIONS.txt").write_text(versions_text())
    print(GOLDEN / "VERSIONS.txt")


if __name__ == "__main__":
    sys.exit(regenerate())
