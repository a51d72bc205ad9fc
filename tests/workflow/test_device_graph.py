"""The truth boundary, by object graph: a device object handed to the procedure leads to no twin.

From the device object every object reachable through :func:`gc.get_referents` (which covers
instance and class attributes, bound methods' ``__self__``, closures' cells, containers), plus
``__self__``/``__closure__``/``__wrapped__`` where an object has them, is visited — transitively,
up to a bound. Module objects and their globals are not followed (from ``sys.modules`` the whole
interpreter is reachable, the test's own frames included); the device's own state is.
"""

from __future__ import annotations

import copy
import gc
import sys
import threading
import types

import numpy as np
import pytest

from aimmcal.simulation.arm import AsBuiltArm
from aimmcal.simulation.budget import ErrorBudget
from aimmcal.simulation.twin import AsBuiltWorld, DigitalTwin
from aimmcal.simulation.workshop import Simulation, load_workshop_and_simulation
from aimmcal.workflow.devices import device_interface
from aimmcal.workflow.workshop import default_workshop_dict, workshop_yaml

TRUTH = (DigitalTwin, AsBuiltWorld, AsBuiltArm, ErrorBudget, Simulation)
LIMIT = 200_000


def reachable(root: object, limit: int = LIMIT) -> list[object]:
    """Every object reachable from ``root`` (see module docs); raises if more than ``limit``."""
    skip = {id(m.__dict__) for m in list(sys.modules.values()) if isinstance(m, types.ModuleType)}
    seen, stack, out = {id(root)}, [root], []
    while stack:
        obj = stack.pop()
        out.append(obj)
        if len(out) > limit:
            raise AssertionError(f"more than {limit} objects reachable: the walk is not bounded by the device")
        if isinstance(obj, types.ModuleType) or id(obj) in skip:
            continue
        nxt = list(gc.get_referents(obj))
        for attr in ("__self__", "__closure__", "__wrapped__"):
            try:
                nxt.append(object.__getattribute__(obj, attr))
            except (AttributeError, TypeError):
                pass
        for o in nxt:
            if id(o) not in seen:
                seen.add(id(o))
                stack.append(o)
    return out


def truth_in(root: object) -> list[str]:
    return sorted({type(o).__name__ for o in reachable(root) if isinstance(o, TRUTH)})


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    d = copy.deepcopy(default_workshop_dict())
    d["workstations"] = d["workstations"][:1]
    d["stations"] = [s for s in d["stations"] if s["workstation"] == "WS1"]
    d["network"]["sees"]["B"] = []
    p = tmp_path_factory.mktemp("ws") / "ws.yaml"
    p.write_text(workshop_yaml(d))
    ws, sim = load_workshop_and_simulation(p)
    return DigitalTwin(ws, sim, seed=2)


def test_the_walk_finds_a_twin_behind_bound_methods_and_closures(twin):
    """The old design (the twin's bound methods as device calls) and a closure over the twin are found."""
    bound = device_interface(
        tracker_distances=twin._tracker_distances,
        ir_board_views=twin._ir_board_views,
        drive_to=twin._drive_to,
        ir_detections=twin._ir_detections,
        station_readings=twin._station_readings,
    )
    assert truth_in(bound) == ["AsBuiltArm", "AsBuiltWorld", "DigitalTwin", "ErrorBudget", "Simulation"]
    hidden = twin.world.arm
    closure = device_interface(
        tracker_distances=lambda: None,
        ir_cameras=lambda: (),
        drive_to=lambda w: None,
        ir_detections=lambda: hidden.errors,
        station_readings=lambda s, k: None,
    )
    assert truth_in(closure) == ["AsBuiltArm"]


def test_the_twins_device_object_leads_to_no_truth(twin):
    dev = twin.devices()
    n_before = len(reachable(dev))
    assert truth_in(dev) == []
    # after calls (replies went over the wire) and with the twin's thread serving, still none
    dev.tracker_distances()
    dev.drive_to("WS1")
    px = dev.ir_detections()
    q = dev.move_to(np.array([0.3, -0.4, 0.6, 0.1, 0.5, 0.2]))
    views = dev.ir_board_views(0)
    assert px.ndim == 3 and q.shape == (6,) and len(views) >= 1
    assert truth_in(dev) == [] and len(reachable(dev)) < 10 * n_before
    for reply in (px, q, views):
        assert truth_in(reply) == []


def test_an_error_comes_back_without_the_twins_frames(twin):
    dev = twin.devices()
    fresh = DigitalTwin(twin.workshop, twin.simulation, seed=5).devices()
    with pytest.raises(RuntimeError, match="no arm visit") as info:
        fresh.station_readings("BS1", 0)
    exc = info.value
    assert exc.__cause__ is None and exc.__context__ is None
    tb, files = exc.__traceback__, []
    while tb is not None:
        files.append(tb.tb_frame.f_code.co_filename)
        tb = tb.tb_next
    assert files and not any("simulation" in f for f in files)  # only the caller's side of the wire
    assert truth_in(dev) == []


def test_the_twins_thread_ends_with_its_device_object(twin):
    def serving() -> set[threading.Thread]:
        return {t for t in threading.enumerate() if t.name == "aimmcal-twin"}

    before = serving()
    dev = twin.devices()
    (mine,) = serving() - before
    dev.drive_to("WS1")
    del dev
    gc.collect()
    mine.join(timeout=30.0)
    assert not mine.is_alive()


def test_a_call_taken_from_a_temporary_device_object_is_answered(twin):
    """``twin.devices().drive_to(...)`` on one line: the object is gone before the call is made; the call
    holds the line, so the thread still answers (it hung forever when the object alone held it), and ends
    once the call is gone too."""

    def serving() -> set[threading.Thread]:
        return {t for t in threading.enumerate() if t.name == "aimmcal-twin"}

    before = serving()
    call = twin.devices().drive_to
    gc.collect()
    (mine,) = serving() - before
    answer: list = []
    worker = threading.Thread(target=lambda c: answer.append(c("WS1")), args=(call,), daemon=True)
    worker.start()
    worker.join(timeout=60.0)
    assert not worker.is_alive() and len(answer) == 1  # answered (drive_to returns None)
    assert mine.is_alive()  # the call still held
    assert truth_in(call) == []
    del call
    gc.collect()
    mine.join(timeout=30.0)
    assert not mine.is_alive()
