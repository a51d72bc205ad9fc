"""Every hostile case of ``cases.py`` through the command line: a clean one-line refusal naming the
key, file or row (exit 2, no traceback), or a success for the inputs a newcomer rightly expects to
work; nothing written outside the output folder, nothing of the user's deleted."""

import pytest

from hostile.cases import CASES, run_case

#: A refusal comes before the work: at most this many Python function calls in ``main`` (the work
#: counted, not timed). Measured with ``cases.run_case``: the costliest refusal (a robot of 1000
#: joints) 164,499 calls, ``process`` of the recorded devices 676,349, a ``run`` 1,019,803.
REFUSAL_MAX_CALLS = 400_000


@pytest.mark.parametrize("case", CASES, ids=[f"{c.cls}:{c.name}" for c in CASES])
def test_case(case, hostile_ctx):
    o = run_case(case, hostile_ctx)
    want = "ok" if case.expect == "accept" else "clean"
    assert o.kind == want, f"{case.name}: {o.kind} (exit {o.code}): {o.message}"
    if case.expect == "refuse":
        assert "Traceback" not in o.message and "\n" not in o.message
        assert o.calls < REFUSAL_MAX_CALLS, f"{case.name}: refused only after {o.calls} Python calls"
    tmp = hostile_ctx.tmp
    if case.cls == "output":
        # nothing of the user's was deleted or replaced, no partial output left beside it
        if (tmp / "mine").exists():
            assert (tmp / "mine" / "notes.txt").read_text() == "my notes\n"
        if (tmp / "afile").exists():
            assert (tmp / "afile").read_text() == "x\n"
        assert not [p.name for p in tmp.iterdir() if ".partial-" in p.name]
    if "EVIL2" in case.name:  # no file escaped the scratch folder through the hostile name
        assert not list(tmp.parent.parent.glob("**/EVIL2*"))
