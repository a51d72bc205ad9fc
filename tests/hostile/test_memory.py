"""The memory cases fail cleanly under a 2 GB address-space limit, each within run_case's 10 s timeout.

No wall-time bound below that: on a loaded 2-core machine a refusal that takes 5 ms alone took over a
second (timings are measured by ``python tests/hostile/cases.py``, not asserted).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

from hostile.cases import CASES

MEMORY_CASES = [
    "alias bomb (billion laughs)",
    "deeply nested list",
    "task_poses 1000000000",
    "common_points 1000000000",
    "camera width 1000000000",
    "CCD width 1e9",
    "a 5 MB description",
    "/dev/zero",
    "3 MB name",
    "1000 joints",
    "a 2 MB cell",
    "a 70 MB file",
    "tracker_distances.csv is /dev/zero",
    "camera width 1e9 in ir_cameras.yaml",
    "300 stations",
    "workstation name of 100 000 characters",
    "integer of 5000 digits",
    "a 0.9 MB description over many lines",
]

_SCRIPT = """
import json, resource, sys
from pathlib import Path
resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))
from hostile.cases import CASES, Ctx, run_case
from aimmcal.cli import _load_commands
from aimmcal.workflow.workshop import default_workshop_dict
_load_commands(); default_workshop_dict()  # imports done: the timings below are the refusals only
ctx = Ctx(Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]))
names = json.loads(sys.argv[4])
out = []
for c in CASES:
    if c.name in names:
        o = run_case(c, ctx, timeout_s=10.0)
        out.append({"case": f"{c.cls}:{c.name}", "kind": o.kind, "seconds": o.seconds, "message": o.message})
print(json.dumps(out))
"""


def test_memory_cases_fail_fast_under_2gb(hostile_ctx):
    assert {c.name for c in CASES} >= set(MEMORY_CASES)
    tests_dir = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tests_dir), *sys.path]), OPENBLAS_NUM_THREADS="1")
    ctx = hostile_ctx
    r = subprocess.run(
        [sys.executable, "-c", _SCRIPT, str(ctx.tmp.parent / "mem"), str(ctx.devices), str(ctx.data), json.dumps(MEMORY_CASES)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    rows = json.loads(r.stdout.splitlines()[-1])
    assert len(rows) >= len(MEMORY_CASES)
    for row in rows:
        assert row["kind"] == "clean", row  # a case past the 10 s timeout is "timeout", not clean
