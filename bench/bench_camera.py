"""Benchmark of the IR camera exterior calibration of ``aimmcal run`` (eq. 7, ``calibrate_ir_array``).

``python bench/bench_camera.py [--out docs/benchmarks.md] [--seeds 4]`` or through
``bench/run_all.py`` (``main(out)``): prints Markdown; with ``out`` rewrites the section between
``<!-- bench:camera:start -->`` / ``<!-- bench:camera:end -->``. About a minute on 2 cores, under
``threadpool_limits(1)`` and one OpenCV thread (``cv2.setNumThreads(1)``, restored afterwards).

``calibrate_ir_array`` on the built-in workshop's IR cameras (true = nominal intrinsics), per
seed, with this tree's code (its default 2× downscaled chessboard search and ``downscale=1``, the
full-resolution search) and with the code of :data:`REFERENCE_COMMIT` (``simulation/render.py``,
``vision/exterior.py`` and ``experiments/guidance.py`` loaded from git history into this process
as temporary modules): wall time (summed over seeds), boards found, and the camera position /
rotation errors of each over all cameras and seeds.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import cv2
import numpy as np
from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402

from aimmcal.experiments.guidance import calibrate_ir_array  # noqa: E402
from aimmcal.workflow.workshop import default_workshop  # noqa: E402

#: The commit before the region-of-interest chessboard search.
REFERENCE_COMMIT = "b5abf98"
START, END = "<!-- bench:camera:start -->", "<!-- bench:camera:end -->"
INTRO = "# Benchmarks\n"
_FILES = {  # module name -> path; imports of later files are redirected to the earlier ones
    "_ref_render": "src/aimmcal/simulation/render.py",
    "_ref_exterior": "src/aimmcal/vision/exterior.py",
    "_ref_guidance": "src/aimmcal/experiments/guidance.py",
}


def reference_calibrate_ir_array():
    """``calibrate_ir_array`` as it was at :data:`REFERENCE_COMMIT`."""
    root = Path(__file__).resolve().parents[1]
    folder = Path(tempfile.mkdtemp(prefix="aimmcal-refcam-"))
    module = None
    for name, path in _FILES.items():
        text = subprocess.run(
            ["git", "show", f"{REFERENCE_COMMIT}:{path}"], cwd=root, check=True, capture_output=True, text=True
        ).stdout
        text = text.replace("from aimmcal.simulation.render import", "from _ref_render import")
        text = text.replace("from aimmcal.vision.exterior import", "from _ref_exterior import")
        file = folder / f"{name}.py"
        file.write_text(text, encoding="utf-8")
        spec = importlib.util.spec_from_file_location(name, file)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return module.calibrate_ir_array


def _one_thread(fn):
    """``fn`` with aimmcal's own threads off (the pipeline of ``calibrate_ir_array`` runs in the caller)."""

    def call(*args, **kwargs):
        saved = os.environ.get("AIMMCAL_CPUS")
        os.environ["AIMMCAL_CPUS"] = "1"
        try:
            return fn(*args, **kwargs)
        finally:
            if saved is None:
                del os.environ["AIMMCAL_CPUS"]
            else:
                os.environ["AIMMCAL_CPUS"] = saved

    return call


def _beside_booting_workers(fn):
    """``fn`` called right after two figure workers were started (they import matplotlib meanwhile)."""

    def call(*args, **kwargs):
        from aimmcal.report.background import FigureWorkers

        workers = FigureWorkers(2)
        try:
            return fn(*args, **kwargs)
        finally:
            workers.close(cancel=True)

    return call


def run(seeds: int = 4) -> tuple[str, dict[str, float]]:
    cams = default_workshop().ir_cameras
    ref = reference_calibrate_ir_array()
    variants = {  # key -> (label, function)
        "ref": (f"reference ({REFERENCE_COMMIT}, whole image)", ref),
        "full": ("this tree, `downscale=1` (full-resolution search in the board region)", partial(calibrate_ir_array, downscale=1)),
        "one": ("this tree, one thread (`AIMMCAL_CPUS=1`)", _one_thread(calibrate_ir_array)),
        "boot": (
            "this tree, with two figure workers booting beside it (as `aimmcal run` did before it started them after this stage)",
            _beside_booting_workers(calibrate_ir_array),
        ),
        "new": (
            "this tree (2× downscaled search + `cornerSubPix`; rendering, noise and solves pipelined over threads)",
            calibrate_ir_array,
        ),
    }
    times = dict.fromkeys(variants, 0.0)
    errs: dict[str, list] = {k: [] for k in variants}
    boards: dict[str, list] = {k: [0, 0] for k in variants}
    for seed in range(seeds):
        for key, (_, fn) in variants.items():
            t = time.perf_counter()
            cal = fn(cams, np.random.default_rng(seed), nominal_cameras=cams)
            times[key] += time.perf_counter() - t
            errs[key].append(np.stack([cal.position_error_mm, cal.rotation_error_rad * 1e3, cal.rms_px], 1))
            if hasattr(cal, "boards_found"):
                boards[key][0] += int(cal.boards_found.sum())
                boards[key][1] += int(cal.boards_seen.sum())
    rows = []
    for key, (label, _) in variants.items():
        e = np.concatenate(errs[key])
        found = f"{boards[key][0]} / {boards[key][1]}" if boards[key][1] else "—"
        rows.append(
            f"| {label} | {times[key] / seeds:.2f} | {found} | {e[:, 0].mean():.3f} | {np.median(e[:, 0]):.3f} | "
            f"{e[:, 0].max():.3f} | {e[:, 1].mean():.4f} | {e[:, 1].max():.4f} | {e[:, 2].mean():.3f} |"
        )
    d = np.concatenate(errs["new"]) - np.concatenate(errs["full"])
    ratio = times["ref"] / times["new"]
    body = "\n".join(
        [
            "## IR camera exterior calibration (`calibrate_ir_array`)",
            "",
            f"{len(cams)} cameras of the built-in workshop, 1280 × 1024 px, {seeds} seeds, one BLAS and one OpenCV thread; "
            f"CPU: {_common.cpu_model()}. Same process, same rendered images (the renderer's outputs are bit-identical); "
            "true intrinsics = nominal. Time per call includes rendering the boards; this tree's variants but the "
            "one-thread one render ahead and solve beside in threads (the reference runs its own code, in one thread).",
            "",
            "| code | s per call | boards found | position error mean (mm) | median | max | rotation error mean (mrad) | max "
            "| RMS residual (px) |",
            "|---|---|---|---|---|---|---|---|---|",
            *rows,
            "",
            f"Speed-up against the reference: **{ratio:.1f}×**; against `downscale=1`: "
            f"**{times['full'] / times['new']:.1f}×**; the threads' pipeline against one thread: "
            f"**{times['one'] / times['new']:.2f}×** (same result to the bit); two figure workers booting beside it "
            f"slow it by **{times['boot'] / times['new']:.2f}×**. Per camera and seed, this tree minus `downscale=1`: "
            f"position error "
            f"{d[:, 0].mean():+.3f} ± {d[:, 0].std():.3f} mm, rotation {d[:, 1].mean():+.4f} ± {d[:, 1].std():.4f} mrad "
            f"(smaller for {(d[:, 0] < 0).mean():.0%} and {(d[:, 1] < 0).mean():.0%} of the cameras).",
        ]
    )
    return body, {"speedup": ratio, "new_s": times["new"] / seeds, "ref_s": times["ref"] / seeds, "full_s": times["full"] / seeds}


def main(out: str | None = None, *, seeds: int = 4) -> dict[str, float]:
    """Run the benchmark, print the Markdown, and with ``out`` rewrite that file's camera section."""
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        with threadpool_limits(1):
            body, summary = run(seeds)
    finally:
        cv2.setNumThreads(threads)
    print(body)
    if out is not None:
        _common.write_section(out, body, start=START, end=END, intro=INTRO)
        print(f"\n[bench_camera] wrote the camera section of {out}", file=sys.stderr)
    return summary


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="Markdown file whose camera section is rewritten")
    parser.add_argument("--seeds", type=int, default=4)
    args = parser.parse_args()
    main(args.out, seeds=args.seeds)
