"""The truth boundary: the procedure talks to device calls only; the scorer alone reads the truth."""

import copy
import dataclasses

import numpy as np
import pytest

from aimmcal.kinematics.fk import tcp_position
from aimmcal.kinematics.model import KinematicModel
from aimmcal.simulation.arm import AsBuiltArm
from aimmcal.simulation.scoring import score
from aimmcal.simulation.twin import AsBuiltWorld, DigitalTwin
from aimmcal.simulation.workshop import Simulation
from aimmcal.workflow.devices import CALLS, device_interface
from aimmcal.workflow.online import OnlineRun, run_procedure
from aimmcal.workflow.task import in_task_box
from aimmcal.workflow.workshop import Workshop, default_workshop_dict, workshop_yaml


def _one_workstation(tmp_path):
    d = copy.deepcopy(default_workshop_dict())
    d["workstations"] = d["workstations"][:1]
    d["stations"] = [s for s in d["stations"] if s["workstation"] == "WS1"]
    d["network"]["sees"]["B"] = []
    d["workstations"][0]["task_poses"] = 30
    p = tmp_path / "ws.yaml"
    p.write_text(workshop_yaml(d))
    return p


@pytest.fixture(scope="module")
def procedure(tmp_path_factory):
    from aimmcal.simulation.workshop import load_workshop_and_simulation

    ws, sim = load_workshop_and_simulation(_one_workstation(tmp_path_factory.mktemp("ws")))
    twin = DigitalTwin(ws, sim, seed=3)
    live = twin.devices()
    calls: list[str] = []

    def logged(name):
        fn = getattr(live, name)

        def call(*args, **kwargs):
            calls.append(name)
            return fn(*args, **kwargs)

        return call

    devices = device_interface(**{n: logged(n) for n in CALLS if hasattr(live, n)})
    run = run_procedure(ws, devices, np.random.default_rng(7))
    return ws, twin, devices, run, calls


def test_devices_have_calls_and_nothing_else(procedure):
    _, twin, _, _, _ = procedure
    dev = twin.devices()
    public = {a for a in dir(dev) if not a.startswith("__")}
    assert public == set(CALLS) - {"ir_cameras"}  # a live cell gives board images, not calibrated cameras
    assert not hasattr(dev, "__dict__")
    with pytest.raises(AttributeError):
        dev.truth = 1  # nothing can be stored on it
    with pytest.raises(TypeError, match="unknown device call"):
        device_interface(truth=lambda: None)


def test_the_workshop_holds_no_truth(procedure):
    ws, twin, _, _, _ = procedure
    fields = {f.name for f in dataclasses.fields(Workshop)}
    assert not fields & {"truth", "simulation", "budget", "errors"}
    assert not any(isinstance(getattr(ws, f), Simulation | AsBuiltArm | AsBuiltWorld | DigitalTwin) for f in fields)
    # the stations as installed differ from the layout drawing the workshop holds
    for s in ws.stations:
        assert not np.allclose(s.T_world_station, twin.world.T_world_station[s.name])


def _walk(obj, seen=None):
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return
    seen.add(id(obj))
    yield obj
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            yield from _walk(getattr(obj, f.name), seen)
    elif isinstance(obj, dict):
        for v in obj.values():
            yield from _walk(v, seen)
    elif isinstance(obj, list | tuple):
        for v in obj:
            yield from _walk(v, seen)


def test_the_procedure_used_device_calls_only_and_returned_no_truth(procedure):
    _, twin, _, run, calls = procedure
    assert isinstance(run, OnlineRun)
    assert set(calls) <= set(CALLS) and {"move_to", "ccd_reading", "station_readings"} <= set(calls)
    truth = twin.simulation.truth
    arm = list(truth.parameter_names[6:])  # the arm and tool (the procedure's models also carry compliances)
    for obj in _walk(run):
        assert not isinstance(obj, DigitalTwin | Simulation | AsBuiltArm | AsBuiltWorld)
        if isinstance(obj, KinematicModel):
            assert not np.allclose(obj.parameters[obj.index(arm)], truth.parameters[6:])  # never the true arm


def test_scorer_compares_with_the_truth(procedure, rng):
    _, twin, _, run, _ = procedure
    s = score(run, twin, rng)
    assert s.before.mean > 2.0 > s.after.mean
    # the real-world estimator: compliance identified, beats the geometric-only fit of the same data
    # (issue 20: with lost motion, gear errors and link bending in the world the margin in the task
    # volume shrank from > 1.3× to 1.10× here, 1.08–1.49× over seeds 0–9 of the built-in workshop);
    # the variance factor passes after re-weighting
    assert run.geometric_only is not None and s.geometric_only.mean > 1.05 * s.after.mean
    # in the task volume the stations surround; over the whole joint space the compliance terms
    # matter more still (4.8× here), and the calibration is an extrapolation there (larger error)
    js = s.joint_space
    assert js is not None and js["geometric_only"].mean > 2.0 * js["after"].mean and js["after"].mean > s.after.mean
    # over the joint space (an extrapolation from the stations) the prediction is short: the model
    # inadequacy is estimated from held-out stations, i.e. where the stations are (measured: 2.3× here,
    # 1.08–2.81× over seeds 0–9 of the built-in workshop; docs/error-budget.md)
    assert 0.8 <= js["after"].mean / run.predicted_joint_space_mm.mean() <= 3.2
    assert in_task_box(
        tcp_position(run.controller, run.task_q),
        run.workshop.workstations[0].T_world_platform,
        run.workshop.workstations[0].task_box_platform,
    ).all()
    assert any(n.endswith(".c") for n in run.result.free)
    assert 0.5 <= run.variance.variance_factor <= 2.0 and run.variance.passed
    assert s.errors["compliance_max_mm"] >= 0.3 and 0.03 <= s.errors["robot_repeatability_mm"] <= 0.15
    assert 0.0 < s.errors["thermal_max_mm"] < 0.2 and s.errors["run_minutes"] > 30
    # scoring visits are fresh visits: the same configurations visited twice differ by the repeatability
    a = twin.visit_tcp(run.task_q[:5], rng=rng)
    b = twin.visit_tcp(run.task_q[:5], rng=rng)
    assert 1e-4 < np.abs(a - b).max() < 0.5


def test_the_task_volume_prediction_is_honest(procedure, rng):
    # issue 20 part 2: under paper-spec (lost motion, gear errors, correlated visits, link bending) the
    # parametric prediction alone was 2.9x too small here (2.13x mean over seeds 0-9 of the built-in
    # workshop). With the unidirectional approach and the model inadequacy from held-out stations the
    # ratio is within the per-seed bounds (measured 0.89-1.30 over seeds 0-9, mean 1.06)
    _, twin, _, run, _ = procedure
    s = score(run, twin, rng)
    ratio = s.after.mean / run.predicted_after_mm.mean()
    assert 0.6 <= ratio <= 1.6, ratio
    assert run.inadequacy is not None and run.inadequacy.folds >= 5 and run.inadequacy.sigma_mm > 0.0
    # the parametric part alone is the optimistic one
    assert run.predicted_parametric_mm.mean() < run.predicted_after_mm.mean()
    assert s.after.mean / run.predicted_parametric_mm.mean() > ratio
    assert run.options.approach_deg > 0  # the measured and the task poses approached from below


def test_orientation_enters_as_frame_points(tmp_path, rng):
    """--orientation: the measured TCP frame as three points, 100 mm legs, fitted with the frame targets."""
    from aimmcal.simulation.workshop import load_workshop_and_simulation
    from aimmcal.workflow.online import FRAME_LEG_MM, FRAME_TARGETS, ProcedureOptions

    ws, sim = load_workshop_and_simulation(_one_workstation(tmp_path))
    twin = DigitalTwin(ws, sim, seed=5)
    run = run_procedure(ws, twin.devices(), np.random.default_rng(8), options=ProcedureOptions(orientation=True, visits=1))
    m = next(m for m in run.measurements if m.frame is not None)
    pts, parts = m.frame
    np.testing.assert_allclose(pts[0], m.p_world, atol=1e-9)  # the first point is the measured TCP
    np.testing.assert_allclose(np.linalg.norm(pts[1:] - pts[0], axis=1), FRAME_LEG_MM, rtol=1e-12)
    assert abs((pts[1] - pts[0]) @ (pts[2] - pts[0])) < 1e-6 * FRAME_LEG_MM**2  # orthogonal legs
    assert parts["sensor"].shape == (9, 9) and parts["station_J"].shape == (9, 6)
    assert set(FRAME_TARGETS) <= set(run.result.model.targets) and len(run.data) == 3 * sum(
        x.p_world is not None for x in run.measurements
    )
    # the true flange axes: the frame legs follow the true TCP orientation within the measurement error
    T = twin.arm().T_world_tcp(m.q[None], twin.minutes, None)[0]
    assert np.linalg.norm((pts[1] - pts[0]) / FRAME_LEG_MM - T[:3, 0]) < 5e-3
    s = score(run, twin, rng)
    assert s.after.mean < s.geometric_only.mean
    assert s.joint_space["after"].mean < 0.5 * s.joint_space["geometric_only"].mean


def test_designed_plan_measures_the_i_optimal_order_within_its_budget(tmp_path):
    from aimmcal.simulation.workshop import load_workshop_and_simulation
    from aimmcal.workflow.online import ProcedureOptions

    ws, sim = load_workshop_and_simulation(_one_workstation(tmp_path))
    twin = DigitalTwin(ws, sim, seed=6)
    run = run_procedure(
        ws, twin.devices(), np.random.default_rng(9), options=ProcedureOptions(plan="designed", budget=30, visits=1)
    )
    log = run.summary
    assert log["plan"] == "designed" and log["chosen"] == 30 < log["candidates"]
    assert sum(m.repeat_of is None for m in run.measurements) == 30
    curve = np.array(log["predicted_rms_mm"])
    finite = curve[np.isfinite(curve)]
    assert finite.size > 0 and np.all(np.diff(finite) <= 1e-12)  # each added configuration helps


def test_budget_needs_the_designed_plan(capsys, tmp_path):
    from aimmcal.cli import main

    assert main(["run", "--budget", "10", "--no-db", "--out", str(tmp_path / "o")]) == 2
    assert "--budget and --target-mm need --plan designed" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_workshop_file_sets_the_designed_plan(tmp_path):
    import pytest

    from aimmcal.errors import DataError
    from aimmcal.workflow.workshop import workshop_from_dict

    d = copy.deepcopy(default_workshop_dict())
    d["procedure"].update(plan="designed", budget=40, measurement_target_mm=0.05)
    ws = workshop_from_dict(d, "ws.yaml")
    assert (ws.plan, ws.plan_budget, ws.measurement_target_mm) == ("designed", 40, 0.05)
    d["procedure"]["plan"] = "best"
    with pytest.raises(DataError, match="ws.yaml: procedure.plan: expected one of all, designed, got 'best'"):
        workshop_from_dict(d, "ws.yaml")
    d["procedure"].update(plan="designed", budget=0)
    with pytest.raises(DataError, match="budget: expected an integer from 1 to 10000, got 0"):
        workshop_from_dict(d, "ws.yaml")
    d["procedure"].update(budget=10, measurement_target_mm=-1)
    with pytest.raises(DataError, match="ws.yaml: procedure.measurement_target_mm: expected a value > 0 mm, got -1"):
        workshop_from_dict(d, "ws.yaml")


def test_a_compliance_is_kept_only_when_identified_and_significant():
    """The rule the trial and the final fit both apply (|c| ≥ k σ_c, and identified at all)."""
    from types import SimpleNamespace

    from aimmcal.workflow.stages.identification import significant as _significant

    r = SimpleNamespace(
        free=("joint2.c", "joint4.c"), estimate=np.array([0.06, 1.4]), std_of=lambda n: {"joint2.c": 0.007, "joint4.c": 0.49}[n]
    )
    assert _significant(r, "joint2.c", 3.0)  # 8.6 σ
    assert not _significant(r, "joint4.c", 3.0)  # 2.9 σ: dropped (designed seed 9, docs/workshop.md)
    assert _significant(r, "joint4.c", 2.5)
    assert not _significant(r, "joint5.c", 0.0)  # fixed by the identifiability analysis: not identified
