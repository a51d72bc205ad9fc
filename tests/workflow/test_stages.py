"""The procedure as a chain of stages: frozen results, run in order, a failure refused by the next stage."""

import copy
import dataclasses

import numpy as np
import pytest

from aimmcal.errors import IdentificationError, NotMeasurableError
from aimmcal.result import Result
from aimmcal.simulation.twin import DigitalTwin
from aimmcal.workflow import procedure
from aimmcal.workflow.devices import CALLS, device_interface
from aimmcal.workflow.procedure import Stage, StageLog, online_run, run_procedure
from aimmcal.workflow.stages import (
    Acquisition,
    Cameras,
    Driving,
    Evaluation,
    Identification,
    Network,
    SecondWorkstation,
    StageFailure,
    StageResult,
    accept,
    acquisition_stage,
    camera_stage,
    driving_stage,
    evaluation_stage,
    identification_stage,
    network_stage,
    second_workstation_stage,
    stage,
)
from aimmcal.workflow.stages.options import resolved_options
from aimmcal.workflow.workshop import default_workshop_dict, workshop_yaml

NAMES = (
    "network",
    "camera exterior calibration",
    "driving mode",
    "machining mode",
    "identification",
    "evaluation",
    "second workstation",
)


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
def chain(tmp_path_factory):
    """The stages of one workstation's procedure, called one by one on the twin's devices."""
    from aimmcal.simulation.workshop import load_workshop_and_simulation

    ws, sim = load_workshop_and_simulation(_one_workstation(tmp_path_factory.mktemp("ws")))
    devices = DigitalTwin(ws, sim, seed=3).devices()
    opt = resolved_options(ws, None)
    rng = np.random.default_rng(7)
    out = [network_stage(ws, devices)]
    out.append(camera_stage(out[-1], ws, devices))
    out.append(driving_stage(out[-1], ws, devices, opt))
    out.append(acquisition_stage(out[-1], ws, devices, opt, rng))
    out.append(identification_stage(out[-1], opt))
    out.append(evaluation_stage(out[-1], ws, opt, rng))
    out.append(second_workstation_stage(out[-1], ws, devices, opt, rng))
    return ws, devices, opt, rng, out


def test_each_stage_gives_its_frozen_result_in_turn(chain):
    _, _, _, _, out = chain
    types = (Network, Cameras, Driving, Acquisition, Identification, Evaluation, SecondWorkstation)
    assert [type(r) for r in out] == list(types)
    assert tuple(r.stage for r in out) == NAMES
    for r in out:
        assert isinstance(r, StageResult) and isinstance(r, Result) and r.success and r.message
        field = dataclasses.fields(r)[0].name
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(r, field, None)
    assert [r.status for r in out] == ["done"] * 6 + ["skipped"]  # one workstation: nothing to move to
    # each result holds the one before it
    assert out[1].network is out[0] and out[2].cameras is out[1] and out[3].driving is out[2]
    assert out[4].acquisition is out[3] and out[5].identification is out[4] and out[6].evaluation is out[5]


def test_the_messages_are_the_stage_summaries(chain):
    _, _, _, _, (net, cams, drv, acq, ident, ev, _) = chain
    assert net.message.startswith(f"{net.stations} base stations located, largest position uncertainty ")
    assert cams.message == f"{len(cams.cameras)} IR cameras, eq. 7 from their board images" and not cams.recorded
    assert drv.message == "platform at WS1 located by the IR array"
    assert acq.message == f"{len(acq.data)} of {len(acq.measurements)} configurations measured at {acq.stations} stations"
    assert ident.message.startswith(f"rank {ident.result.identifiability.rank} of ")
    assert f"{ev.compensation.solved.sum()} of {len(ev.task_q)} task poses compensated" in ev.message


def test_the_assembled_run_is_the_chains(chain):
    ws, _, opt, rng, out = chain
    run = online_run(out[-1], ws, opt, rng, ())
    ident, ev = out[4], out[5]
    assert run.result is ident.result and run.task_q is ev.task_q and run.measurements is out[3].measurements
    assert run.second_result is None and run.second_measurements == () and set(run.rough_base) == {"WS1"}
    assert run.success and run.status == "calibrated" and "predicted task-pose error" in run.message


def test_station_measurements_say_whether_they_measured(chain):
    ms = chain[4][3].measurements
    assert all(m.success == (m.p_world is not None) for m in ms)
    assert {m.status for m in ms} <= {"measured", "not_measured"}
    assert all(m.message == m.reason for m in ms)


def test_a_failing_stage_says_so_and_the_next_refuses_it(chain):
    ws, devices, opt, rng, out = chain
    nothing = device_interface(
        **{n: getattr(devices, n) for n in CALLS if hasattr(devices, n) and n != "recorded_visits"},
        recorded_visits=lambda workstation: [],
    )
    failed = acquisition_stage(out[2], ws, nothing, opt, rng)
    assert isinstance(failed, StageFailure) and isinstance(failed, Result)
    assert not failed.success and failed.status == "failed" and failed.stage == "machining mode"
    assert "no station became measurable" in failed.message
    with pytest.raises(NotMeasurableError, match=r"no station became measurable \(guidance: no reachable configuration\)"):
        identification_stage(failed, opt)
    with pytest.raises(NotMeasurableError, match="no station became measurable"):
        failed.require(NotMeasurableError)


def test_a_stage_refuses_the_result_of_another_stage(chain):
    ws, _, opt, rng, out = chain
    with pytest.raises(TypeError, match=r"^evaluation: needs the result of Identification, got Acquisition$"):
        evaluation_stage(out[3], ws, opt, rng)
    with pytest.raises(TypeError, match=r"^x: needs the result of Network, got NoneType$"):
        accept(None, Network, "x")


# ---------------------------------------------------------------- the chain of run_procedure, on fakes
@dataclasses.dataclass(frozen=True)
class _Done(StageResult):
    stage: str

    @property
    def message(self):
        return f"{self.stage} done"


def _fake_chain(monkeypatch, fail_at=None):
    """Replace the procedure's stages by fakes that log their calls; ``fail_at`` raises there."""
    calls = []

    def fake(name, needs):
        @stage(name, needs=needs)
        def run(previous, *args, **kwargs):
            assert not calls or previous.stage == calls[-1]  # each stage gets the one before it
            calls.append(name)
            if name == fail_at:
                raise IdentificationError(f"{name} went wrong")
            return _Done(name)

        return run

    funcs = (
        "network_stage",
        "camera_stage",
        "driving_stage",
        "acquisition_stage",
        "identification_stage",
        "evaluation_stage",
        "second_workstation_stage",
    )
    for i, (fn, name) in enumerate(zip(funcs, NAMES, strict=True)):
        monkeypatch.setattr(procedure, fn, fake(name, _Done if i else None))
    monkeypatch.setattr(procedure, "check_task_volumes", lambda ws: None)
    monkeypatch.setattr(procedure, "resolved_options", lambda ws, o: o)

    def assembled(second, ws, opt, rng, stages):
        accept(second, _Done, "the on-line run")
        return second, stages

    monkeypatch.setattr(procedure, "online_run", assembled)
    return calls


def test_run_procedure_runs_the_stages_in_order(monkeypatch):
    calls = _fake_chain(monkeypatch)
    told, said = [], []
    last, stages = run_procedure(None, None, None, on_stage=told.append, progress=lambda m, f: said.append((m, f)))
    assert tuple(calls) == NAMES and last.stage == "second workstation"
    assert [s.name for s in stages] == list(NAMES) and [s.summary for s in stages] == [f"{n} done" for n in NAMES]
    assert list(stages) == told and all(isinstance(s, Stage) and s.seconds >= 0 for s in stages)
    assert said == [(f"{n}: {n} done", 1.0) for n in NAMES]


def test_run_procedure_ends_with_the_error_of_the_stage_that_failed(monkeypatch):
    calls = _fake_chain(monkeypatch, fail_at="identification")
    told = []
    with pytest.raises(IdentificationError, match=r"^identification went wrong$"):
        run_procedure(None, None, None, on_stage=told.append)
    assert tuple(calls) == NAMES[:5]  # the later stages refused it before doing anything
    assert [s.name for s in told] == list(NAMES[:4])


def test_the_stage_log_skips_skipped_and_failed_results():
    log = StageLog()
    failure = StageFailure("x", IdentificationError("no"))
    assert log.ended(failure) is failure
    skipped = SecondWorkstation(None)
    assert log.ended(skipped) is skipped and skipped.message == "one workstation: nothing to move to"
    assert log.stages == []


def test_the_inadequacy_says_whether_it_was_estimated():
    from aimmcal.workflow.inadequacy import Inadequacy

    est = Inadequacy(0.0004, 5, ("BS3",), 0.05, 0.04)
    assert est.success and est.status == "estimated" and est.message.startswith("model inadequacy 0.0200 mm per axis")
    none = Inadequacy(0.0, 0, (), float("nan"), float("nan"))
    assert not none.success and none.status == "too_few_stations"
    failed = Inadequacy(0.0, 0, ("BS1", "BS2"), float("nan"), float("nan"))
    assert failed.status == "every_fold_failed" and "BS1, BS2" in failed.message
    with pytest.raises(IdentificationError, match="every fold failed"):
        failed.require()


def test_the_transmission_terms_kept_are_the_final_structure(chain):
    # ProcedureOptions.transmission: the terms chosen are the final fit's structure, each free and kept in
    # it (significant, plausible, determined), and the evaluation's held-out fits and prediction use it
    from aimmcal.workflow.stages.identification import term_kept

    ws, _, opt, _, out = chain
    on = dataclasses.replace(opt, transmission=True)
    ident = identification_stage(out[3], on)
    assert out[4].terms == () and out[4].result.model.transmission_terms == ()  # the default: none
    assert "transmission" not in out[4].message  # and the stage says what it said before
    terms = ident.terms
    assert terms and ident.result.model.transmission_terms == terms  # measured: (5, 1), (5, 2), (6, 1) here
    assert "transmission terms (joint/order) " + ", ".join(f"{j}/{h}" for j, h in terms) in ident.message
    assert all(term_kept(ident.result, t, on) for t in terms)
    assert {n for n in ident.result.free if ident.result.model.is_transmission(n)} <= set(
        ident.result.model.transmission_parameter_names
    )
    ev = evaluation_stage(ident, ws, on, np.random.default_rng(7))
    assert ev.success and ev.inadequacy.folds >= 5
    off = identification_stage(out[3], dataclasses.replace(opt, transmission=False))
    np.testing.assert_array_equal(off.result.model.parameters, out[4].result.model.parameters)  # off: the default, to the bit
