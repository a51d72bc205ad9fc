"""Wall time of ``aimmcal run --seed 0`` and ``aimmcal experiment guidance --trials 200`` against older trees.

``python bench/bench_online.py [--out docs/benchmarks.md] [--repeats 3]`` or through
``bench/run_all.py`` (``main(out)``): prints Markdown; with ``out`` rewrites the section between
``<!-- bench:online:start -->`` / ``<!-- bench:online:end -->``. About 6 minutes at 3 repeats.

Each command runs as a fresh process (``python -c 'from aimmcal.cli import run; run()'``, the
console script's body) with ``PYTHONPATH`` pointing at one tree's ``src`` and
``OPENBLAS_NUM_THREADS=1``: this tree, :data:`OLD_COMMIT` (the goal of issue 12 is ≤ 0.4× its
time) and :data:`BASE_COMMIT` (where this tree's speed-ups started, same world model). The
older trees come from ``git archive`` into a temporary folder. Variants run round-robin, the
order rotated every round, so the machine's load falls on all of them alike; the wall time of
each run (process start to exit: imports, the work, writing the report) and the 1-minute load
average before it are recorded, and the process's CPU time (user + system, from
``getrusage(RUSAGE_CHILDREN)``: much less sensitive to the other users of a shared machine than
the wall time). Ratios are taken per round (run against run of the same round) and their median
reported, with the medians and bests of the times.

The results files are compared too: this tree against :data:`BASE_COMMIT` (identical, apart from
the stage timings, until the chessboard search in a downscaled image changed the IR cameras'
calibration; the base rows of the headline tables show by how much); against :data:`OLD_COMMIT` the world model differs (default
error profile ``paper-spec``, three visits per configuration, more stations, compliance, VCE),
so its headline figures are printed side by side, for today's default and ``--errors ideal``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402

#: The code the issue's goal is measured against.
OLD_COMMIT = "a8a7b0a"
#: This branch's starting point: the same world model as this tree.
BASE_COMMIT = "95684f8"
START, END = "<!-- bench:online:start -->", "<!-- bench:online:end -->"
INTRO = "# Benchmarks\n"
ROOT = Path(__file__).resolve().parents[1]
RUN = ["run", "--seed", "0", "--no-db"]
GUIDANCE = ["experiment", "guidance", "--trials", "200"]
_ENTRY = "import sys; from aimmcal.cli import run; sys.argv[0] = 'aimmcal'; sys.exit(run())"


def extract(commit: str, folder: Path) -> Path:
    """``src`` of ``commit`` (``git archive``) under ``folder``; returns the ``src`` path."""
    dest = folder / commit
    if not (dest / "src" / "aimmcal").is_dir():
        dest.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "archive", commit, "src"], cwd=ROOT, check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest / "src"


def run_once(src: Path, args: list[str], work: Path, tag: str) -> tuple[float, float, dict]:
    """Wall time and CPU time (user + system, s) of one CLI run with ``src`` first on the path; its results JSON."""
    out, js = work / f"{tag}-out", work / f"{tag}.json"
    extra = ["--out", str(out), "--json", str(js)] if args[0] == "run" else ["--json", str(js)]
    env = {**os.environ, "PYTHONPATH": str(src), "OPENBLAS_NUM_THREADS": "1"}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _ENTRY, *args, *extra], env=env, cwd=work, capture_output=True, text=True)
    dt = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode != 0:
        raise RuntimeError(f"{tag}: exit {proc.returncode}: {proc.stderr.strip()[-400:]}")
    return dt, cpu, json.loads(js.read_text())


def _strip(doc: dict) -> dict:
    return {k: v for k, v in doc.items() if k != "stages"}


def _fig(doc: dict, key: str, sub: str = "mean_mm") -> str:
    v = doc.get(key)
    if isinstance(v, dict):
        v = v.get(sub)
    return "—" if v is None else f"{v:.4g}"


def run(repeats: int = 3) -> str:
    work = Path(tempfile.mkdtemp(prefix="aimmcal-bench-online-"))
    new_src = ROOT / "src"
    old_src, base_src = extract(OLD_COMMIT, work), extract(BASE_COMMIT, work)
    variants = {  # name -> (src, args)
        "run old": (old_src, RUN),
        "run base": (base_src, RUN),
        "run new": (new_src, RUN),
        "run base ideal": (base_src, [*RUN, "--errors", "ideal"]),
        "run new ideal": (new_src, [*RUN, "--errors", "ideal"]),
        "guidance old": (old_src, GUIDANCE),
        "guidance base": (base_src, GUIDANCE),
        "guidance new": (new_src, GUIDANCE),
    }
    names = list(variants)
    times: dict[str, list[float]] = {n: [] for n in names}
    cpus: dict[str, list[float]] = {n: [] for n in names}
    loads: list[float] = []
    docs: dict[str, dict] = {}
    load_start = os.getloadavg()
    for r in range(repeats):
        order = names[r % len(names) :] + names[: r % len(names)]
        for n in order:
            loads.append(os.getloadavg()[0])
            src, args = variants[n]
            dt, cpu, doc = run_once(src, args, work, n.replace(" ", "_"))
            times[n].append(dt)
            cpus[n].append(cpu)
            docs.setdefault(n, doc)
            print(
                f"[bench_online] round {r + 1}/{repeats} {n}: {dt:.2f} s, CPU {cpu:.2f} s (load {loads[-1]:.2f})", file=sys.stderr
            )
    load_end = os.getloadavg()
    t = {n: np.array(v) for n, v in times.items()}
    c = {n: np.array(v) for n, v in cpus.items()}

    def ratio(a: str, b: str, x: dict[str, np.ndarray]) -> tuple[float, float, float]:
        q = x[a] / x[b]
        return float(np.median(q)), float(q.min()), float(q.max())

    lines = [
        f"Machine: {_common.cpu_model()}, {os.cpu_count()} logical CPUs; load average (1, 5, 15 min) "
        f"{', '.join(f'{x:.2f}' for x in load_start)} at start, {', '.join(f'{x:.2f}' for x in load_end)} at end; "
        f"1-minute load before the runs: {min(loads):.2f}–{max(loads):.2f} (median {np.median(loads):.2f}). "
        f"{repeats} rounds, variants round-robin (order rotated per round), one process per run, "
        "`OPENBLAS_NUM_THREADS=1`. Old = "
        f"`{OLD_COMMIT}`, base = `{BASE_COMMIT}` (this branch's start, same world model as this tree).",
        "",
        "| variant | wall: median s | best s | runs | CPU (user + sys): median s | best s |",
        "|---|---:|---:|---|---:|---:|",
    ]
    for n in names:
        lines.append(
            f"| {n} | {np.median(t[n]):.2f} | {t[n].min():.2f} | {', '.join(f'{x:.1f}' for x in t[n])} | "
            f"{np.median(c[n]):.2f} | {c[n].min():.2f} |"
        )
    lines += ["", "| ratio (per round: median [min–max]) | wall | CPU | wall, best / best |", "|---|---|---|---:|"]
    pairs = [
        ("run new", "run old"),
        ("run new ideal", "run old"),
        ("run new", "run base"),
        ("run new ideal", "run base ideal"),
        ("guidance new", "guidance old"),
        ("guidance new", "guidance base"),
    ]
    for a, b in pairs:
        m, lo, hi = ratio(a, b, t)
        mc, loc, hic = ratio(a, b, c)
        lines.append(
            f"| {a} / {b} | **{m:.2f}** [{lo:.2f}–{hi:.2f}] | **{mc:.2f}** [{loc:.2f}–{hic:.2f}] | {t[a].min() / t[b].min():.2f} |"
        )
    same = {
        "run": _strip(docs["run new"]) == _strip(docs["run base"]),
        "run --errors ideal": _strip(docs["run new ideal"]) == _strip(docs["run base ideal"]),
        "guidance": docs["guidance new"] == docs["guidance base"],
    }
    lines += [
        "",
        "Results against base (JSON, stage timings left out): "
        + ", ".join(f"{k} {'identical' if v else '**differ**'}" for k, v in same.items())
        + ". Since the chessboard search in a downscaled image (issue 12 item 4) the IR cameras' "
        "calibration differs from base's, and every figure that goes through the IR platform fix with it: "
        "see the base and new rows below.",
        "",
    ]
    lines += [
        "Headline figures (the world model differs between old and today):",
        "",
        "| run | before mean mm | after mean mm | compensated mean mm | measured configurations | "
        "IR platform error mm | IR camera position error max mm |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for n in ("run old", "run base", "run new", "run base ideal", "run new ideal"):
        d = docs[n]
        ir = (d.get("errors") or {}).get("ir_platform_error_mm")
        cam = (d.get("guidance") or {}).get("ir_camera_position_error_mm_max")
        lines.append(
            f"| {n} | {_fig(d, 'before')} | {_fig(d, 'after')} | {_fig(d, 'compensated')} | "
            f"{d['measurements']['measured']} | {'—' if ir is None else f'{ir:.4g}'} | "
            f"{'—' if cam is None else f'{cam:.4g}'} |"
        )
    lines += [
        "",
        "| guidance | success rate | platform error mean mm | marker error mean mm | final offset mean mm | "
        "station error mean µm | IR camera position error mean mm | IR camera rotation error mean mrad |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for n in ("guidance old", "guidance base", "guidance new"):
        d = docs[n]
        ir = d.get("ir_calibration") or {}
        lines.append(
            f"| {n} | {d['success_rate']:.3f} | {_fig(d, 'platform_error_mm', 'mean')} | "
            f"{_fig(d, 'marker_error_mm', 'mean')} | {_fig(d, 'final_offset_mm', 'mean')} | "
            f"{_fig(d, 'station_error_um', 'mean')} | {_fig(ir, 'position_error_mm', 'mean')} | "
            f"{_fig(ir, 'rotation_error_mrad', 'mean')} |"
        )
    stages = {n: {s["name"]: s["seconds"] for s in docs[n].get("stages", [])} for n in ("run old", "run base", "run new")}
    all_stages = list(dict.fromkeys(s for v in stages.values() for s in v))
    lines += [
        "",
        "Stage times of the first round's runs (s, from the results JSON; the rest of a run's wall time is "
        "start-up, imports, twin set-up and writing the outputs):",
        "",
        "| stage | " + " | ".join(stages) + " |",
        "|---|" + "---:|" * len(stages),
    ]
    for s in all_stages:
        lines.append(f"| {s} | " + " | ".join(f"{stages[n][s]:.2f}" if s in stages[n] else "—" for n in stages) + " |")
    return "\n".join(lines)


def main(out: str | None = None, repeats: int = 3) -> str:
    body = "## Whole commands: `aimmcal run` and the guidance experiment (`bench_online.py`)\n\n" + run(repeats)
    print(body)
    if out:
        _common.write_section(out, body, start=START, end=END, intro=INTRO)
    return body


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", help="Markdown file whose bench:online section is rewritten")
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args()
    main(a.out, a.repeats)
