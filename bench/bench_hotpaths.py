"""The on-line run's hot paths against an earlier revision of the code, in one process.

Not part of the test suite. The package at ``--rev`` (default: the code before the hot-path work of
issue 12) is extracted with ``git archive`` into a temporary directory and imported as
``aimmcal_old`` next to the working tree's ``aimmcal``; each workload is built in both from the same
numbers and timed in alternating rounds (``--repeats``, default 5; CPU time, best and median), and
the two results are compared **to the bit**. Workloads (the shapes ``aimmcal run`` and ``aimmcal
experiment guidance`` produce):

* ``inverse_kinematics`` one pose per call (60 calls), KR 500 with a payload and link masses and
  compliant joints, and the rigid KR 500;
* ``inverse_kinematics`` of 24 goals × 24 random starts in one call (60 iterations at most);
* ``locate_target`` (sphere fit + station transfer) of 60 reading sets of the paper's base station;
* ``AsBuiltArm.T_world_tcp`` at one configuration, 200 visits (the twin's true arm).

Run ``python bench/bench_hotpaths.py [--rev REV]`` (table on stdout) or with ``--out
docs/benchmarks.md`` (rewrites its section between ``<!-- bench:hotpaths:start -->`` / ``end``).
"""

from __future__ import annotations

import argparse
import importlib
import io
import re
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402  (bench/_common.py: shared helpers)

START = "<!-- bench:hotpaths:start -->"
END = "<!-- bench:hotpaths:end -->"
INTRO = "# Benchmarks\n"
DEFAULT_REV = "f8e23b8"  # main before the hot-path commits of issue 12 ("faster on-line run")
REPO = Path(__file__).resolve().parents[1]


def old_package(rev: str, where: Path) -> None:
    """Extract ``src/aimmcal`` at ``rev`` into ``where/aimmcal_old`` with its imports renamed."""
    tar = subprocess.run(
        ["git", "-C", str(REPO), "archive", "--format=tar", rev, "src/aimmcal"], check=True, capture_output=True
    ).stdout
    with tarfile.open(fileobj=io.BytesIO(tar)) as tf:
        tf.extractall(where, filter="data")
    pkg = where / "aimmcal_old"
    (where / "src" / "aimmcal").rename(pkg)
    for f in pkg.rglob("*.py"):
        text = f.read_text(encoding="utf-8")
        text = re.sub(r"\baimmcal(?=[.\s])", "aimmcal_old", text)
        f.write_text(text, encoding="utf-8")


def workloads(pkg: str) -> dict[str, Callable[[], list]]:
    """The workloads built from package ``pkg`` (``"aimmcal"`` or ``"aimmcal_old"``)."""
    K = importlib.import_module(f"{pkg}.kinematics")
    C = importlib.import_module(f"{pkg}.kinematics.compliance")
    B = importlib.import_module(f"{pkg}.metrology.base_station")
    A = importlib.import_module(f"{pkg}.simulation.arm")
    E = importlib.import_module(f"{pkg}.simulation.budget")
    T = importlib.import_module(f"{pkg}.transforms")
    rng = np.random.default_rng(12)
    rigid = K.kuka_kr500()
    load = C.LoadModel(payload_kg=125.0, payload_com_mm=(0.0, 0.0, 250.0), link_masses_kg=(600.0, 400.0, 300.0, 55.0, 35.0, 12.0))
    compliant = rigid.with_load(load).with_parameters({"joint2.c": 5e-8, "joint3.c": 8e-8, "joint5.c": 3e-7})
    lim = rigid.joint_limits
    q = rng.uniform(0.6 * lim[:, 0], 0.6 * lim[:, 1], size=(60, 6))
    q0 = q + rng.normal(0.0, 0.02, q.shape)
    goals_rigid, goals_load = K.forward_kinematics(rigid, q), K.forward_kinematics(compliant, q)
    gq = rng.uniform(0.6 * lim[:, 0], 0.6 * lim[:, 1], size=(24, 6))
    starts = rng.uniform(0.9 * lim[:, 0], 0.9 * lim[:, 1], size=(24, 24, 6))
    goals_batch = np.broadcast_to(K.forward_kinematics(compliant, gq)[:, None], (24, 24, 4, 4))
    station, target = B.design_base_station(sigma=0.002)
    poses = [T.from_xyz_euler(rng.normal(0, 1.0, 3), rng.normal(0, 0.005, 3)) @ station.T_station_target_nominal for _ in range(60)]
    # the readings' simulation moved to aimmcal.simulation.stations (issue 19); the reference commit has it here
    simulate = (
        getattr(B, "simulate_sensor_readings", None)
        or importlib.import_module(f"{pkg}.simulation.stations").simulate_sensor_readings
    )
    readings = [simulate(station, target, P, rng) for P in poses]
    arm = A.AsBuiltArm(rigid, E.ArmErrors())
    qa = q[:1]

    def ik_single(model, goals):
        return lambda: [K.inverse_kinematics(model, g, s, tol_mm=1e-4, tol_rad=1e-7) for g, s in zip(goals, q0, strict=True)]

    return {
        "IK, one pose per call (compliant, 60 calls)": ik_single(compliant, goals_load),
        "IK, one pose per call (rigid, 60 calls)": ik_single(rigid, goals_rigid),
        "IK, 24 goals × 24 starts in one call (compliant)": lambda: [
            K.inverse_kinematics(compliant, goals_batch, starts, tol_mm=1e-3, tol_rad=1e-6, max_iterations=60)
        ],
        "locate_target (60 reading sets)": lambda: [B.locate_target(station, target, r) for r in readings],
        "AsBuiltArm.T_world_tcp (200 visits)": lambda: [arm.T_world_tcp(qa, 10.0 + 0.1 * i, None) for i in range(200)],
    }


def _arrays(x: object) -> list[np.ndarray]:
    """Every number of a result, as arrays, in a fixed order (dataclass fields, sequences, arrays)."""
    if x is None or isinstance(x, str):
        return []
    if isinstance(x, np.ndarray | float | int | bool | np.generic):
        return [np.asarray(x)]
    if isinstance(x, list | tuple):
        return [a for v in x for a in _arrays(v)]
    if hasattr(x, "__dataclass_fields__"):
        return [a for f in x.__dataclass_fields__ for a in _arrays(getattr(x, f))]
    return []


def identical(a: list, b: list) -> bool:
    xa, xb = _arrays(a), _arrays(b)
    return len(xa) == len(xb) and all(
        u.shape == v.shape and np.array_equal(u, v, equal_nan=True) for u, v in zip(xa, xb, strict=True)
    )


def run(rev: str, repeats: int) -> str:
    from aimmcal._threads import single_blas_thread

    with tempfile.TemporaryDirectory() as tmp:
        old_package(rev, Path(tmp))
        sys.path.insert(0, tmp)
        old, new = workloads("aimmcal_old"), workloads("aimmcal")
        rows = []
        with single_blas_thread():
            for name in new:
                fo, fn = old[name], new[name]
                same = identical(fo(), fn())  # also the warm-up round
                to, tn = [], []
                for _ in range(repeats):
                    for f, ts in ((fo, to), (fn, tn)):
                        t0 = time.process_time()
                        f()
                        ts.append(time.process_time() - t0)
                rows.append((name, min(to), statistics.median(to), min(tn), statistics.median(tn), same))
    lines = [
        f"Hot paths of the on-line run: this tree against `{rev}`, same process, {repeats} alternating rounds,",
        f"CPU seconds (best / median); CPU: {_common.cpu_model()}.",
        "",
        "| workload | before (s) | now (s) | now / before (best, median) | results identical |",
        "|---|---:|---:|---:|:---:|",
    ]
    for name, bo, mo, bn, mn, same in rows:
        lines.append(
            f"| {name} | {bo:.3f} / {mo:.3f} | {bn:.3f} / {mn:.3f} | {bn / bo:.2f}, {mn / mo:.2f} | "
            f"{'to the bit' if same else '**no**'} |"
        )
    return "\n".join(lines) + "\n"


def main(out: str | None = None, *, rev: str = DEFAULT_REV, repeats: int = 5) -> None:
    body = run(rev, repeats)
    print(body)
    if out:
        _common.write_section(out, "## Hot paths of the on-line run\n\n" + body, start=START, end=END, intro=INTRO)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out")
    ap.add_argument("--rev", default=DEFAULT_REV, help=f"the earlier revision (default {DEFAULT_REV})")
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    main(a.out, rev=a.rev, repeats=a.repeats)
