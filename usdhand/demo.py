"""``usdhand demo``: the whole pipeline on the embedded sample hand, into one folder."""
from __future__ import annotations

from pathlib import Path

from usdhand.diagnostics import terminal_progress
from usdhand.fileio.outputs import check_output_file, check_output_folder
from usdhand.render.job import render_file
from usdhand.samplehand.hand import make_sample_hand
from usdhand.usd.authoring import animate_file, rig_file, write_sample
from usdhand.usd.bake import bake
from usdhand.usd.schema import schema_dir


def run_demo(folder: Path, vertices: int = 7500) -> dict[str, Path]:
    """sample -> rig -> fist animation -> bake -> a turntable of the fist and a contact sheet
    of the animation; returns the files and folders written."""
    check_output_folder(folder)
    files = {
        "sample": folder / "hand.usda",
        "rigged": folder / "hand_rigged.usda",
        "animation": folder / "hand_fist.usda",
        "baked": folder / "hand_fist_baked.usdc",
        "turntable": folder / "turntable",
        "frames": folder / "frames",
    }
    for name, path in files.items():  # every output checked before any work
        (check_output_folder if name in ("turntable", "frames") else check_output_file)(path)
    folder.mkdir(parents=True, exist_ok=True)
    write_sample(make_sample_hand(vertices, "right"), str(files["sample"]))
    print(f"sample hand      {files['sample']}")
    rig_file(str(files["sample"]), str(files["rigged"]))
    print(f"rigged           {files['rigged']}")
    animate_file(str(files["rigged"]), "fist", str(files["animation"]))
    print(f"fist animation   {files['animation']}")
    report = bake(str(files["animation"]), str(files["baked"]),
                  progress=terminal_progress("baking"))
    print(f"baked            {files['baked']} ({report.frames} frames)")
    spin = render_file(str(files["baked"]), str(files["turntable"]), turntable=8, sheet=True,
                       progress=terminal_progress("turntable"))
    print(f"turntable        {files['turntable']}/ ({len(spin.images)} views of the fist, "
          f"{spin.sheet.name})")
    anim = render_file(str(files["baked"]), str(files["frames"]), size=(256, 256),
                       sheet=True, progress=terminal_progress("rendering"))
    files["sheet"] = anim.sheet
    print(f"contact sheet    {anim.sheet} ({len(anim.images)} frames)")
    print(f"open it with:    PXR_PLUGINPATH_NAME={schema_dir()} usdview {files['baked']}")
    return files
