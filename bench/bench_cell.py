"""Wall time of ``aimmcal run`` over OPC UA (``cell serve`` + ``run --cell``) against the in-process run.

``python bench/bench_cell.py [--out docs/benchmarks.md] [--repeats 3] [--seed 0]`` or through
``bench/run_all.py`` (``main(out)``): prints Markdown; with ``out`` rewrites the section between
``<!-- bench:cell:start -->`` / ``<!-- bench:cell:end -->``. About 1.5 minutes per repeat.

Each round runs, in an order rotated every round, (a) ``aimmcal run --seed K --no-db`` as a fresh
process and (b) ``aimmcal run --cell URL --no-db`` as a fresh process against an ``aimmcal cell
serve --seed K`` on 127.0.0.1 started (and waited for) before the clock starts: a cell is there
before a run begins. Both are timed from process start to exit (imports, the work, the report).
The ratio (b)/(a) is taken per round and its median reported (issue 19's target: ≤ 1.5), with the
medians of the times, and the client's call statistics (its last stderr line). The results files of
(a) and (b) are compared: the calibrated parameters must agree to 1e-9.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402

START, END = "<!-- bench:cell:start -->", "<!-- bench:cell:end -->"
INTRO = "# Benchmarks\n"
ROOT = Path(__file__).resolve().parents[1]
_ENTRY = "import sys; from aimmcal.cli import run; sys.argv[0] = 'aimmcal'; sys.exit(run())"


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=str(ROOT / "src"), OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(seed: int) -> tuple[subprocess.Popen, str]:
    url = f"opc.tcp://127.0.0.1:{_port()}"
    p = subprocess.Popen(
        [sys.executable, "-c", _ENTRY, "cell", "serve", "--seed", str(seed), "--endpoint", url],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )
    for line in p.stderr:
        if "cell: serving" in line:
            return p, url
    raise RuntimeError(f"cell serve did not start (exit {p.wait()})")


def _timed(argv: list[str]) -> tuple[float, str]:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", _ENTRY, *argv], capture_output=True, text=True, env=_env(), check=False)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)}: exit {r.returncode}\n{r.stderr[-2000:]}")
    return dt, r.stderr


def measure(repeats: int, seed: int) -> dict:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for k in range(repeats):
            times, stats = {}, ""
            for variant in ("inproc", "cell") if k % 2 == 0 else ("cell", "inproc"):
                out = d / f"{variant}{k}"
                if variant == "inproc":
                    times[variant], _ = _timed(
                        ["run", "--seed", str(seed), "--no-db", "--out", str(out), "--json", str(out) + ".json"]
                    )
                else:
                    server, url = _serve(seed)
                    try:
                        times[variant], err = _timed(
                            ["run", "--cell", url, "--no-db", "--out", str(out), "--json", str(out) + ".json"]
                        )
                    finally:
                        server.kill()
                        server.wait()
                    stats = next((x for x in err.splitlines() if x.startswith("cell opc.tcp")), "")
            a = {r["name"]: r["estimate"] for r in json.loads(Path(f"{d}/inproc{k}.json").read_text())["parameters"]}
            b = {r["name"]: r["estimate"] for r in json.loads(Path(f"{d}/cell{k}.json").read_text())["parameters"]}
            diff = max(abs(a[n] - b[n]) for n in a)
            rows.append(
                {
                    **times,
                    "ratio": times["cell"] / times["inproc"],
                    "parameter_diff": diff,
                    "stats": stats,
                    "load": os.getloadavg()[0],
                }
            )
    return {
        "rows": rows,
        "ratio": float(np.median([r["ratio"] for r in rows])),
        "inproc_s": float(np.median([r["inproc"] for r in rows])),
        "cell_s": float(np.median([r["cell"] for r in rows])),
        "parameter_diff": max(r["parameter_diff"] for r in rows),
    }


def markdown(res: dict, seed: int) -> str:
    lines = [
        "## OPC UA cell against the in-process run (`bench/bench_cell.py`)",
        "",
        f"`aimmcal run --seed {seed} --no-db` against `aimmcal cell serve --seed {seed}` + `aimmcal run --cell URL --no-db` "
        f"on 127.0.0.1, each a fresh process, {len(res['rows'])} rounds, order rotated; CPU: {_common.cpu_model()}, "
        f"{os.cpu_count()} cores (shared).",
        "",
        "| round | in process / s | over OPC UA / s | ratio | parameter diff | 1-min load |",
        "|---|---|---|---|---|---|",
    ]
    for i, r in enumerate(res["rows"], 1):
        lines.append(
            f"| {i} | {r['inproc']:.1f} | {r['cell']:.1f} | {r['ratio']:.2f} | {r['parameter_diff']:.1e} | {r['load']:.1f} |"
        )
    lines += [
        "",
        f"Median ratio **{res['ratio']:.2f}** (target ≤ 1.5); median times {res['inproc_s']:.1f} s in process, "
        f"{res['cell_s']:.1f} s over OPC UA. Client statistics (last round): `{res['rows'][-1]['stats']}`.",
    ]
    return "\n".join(lines) + "\n"


def main(out: str | None = None, repeats: int = 3, seed: int = 0) -> str:
    res = measure(repeats, seed)
    text = markdown(res, seed)
    if out:
        _common.write_section(out, text, start=START, end=END, intro=INTRO)
    return text


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    print(main(a.out, a.repeats, a.seed))
