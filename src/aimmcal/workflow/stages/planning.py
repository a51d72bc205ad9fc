"""Configuration planning: which joint configurations the arm measures at a workstation.

Each station's nominal measuring pose is reached with the target turned by ``k · 360°/rotations``
(the sphere layout is symmetric, the TCP on its axis) and in up to ``branches`` inverse-kinematics
branches of the controller's model, so that one station gives several joint configurations for the
same TCP position (:func:`station_jobs`). The designed plan (:func:`designed_order`) orders and
cuts them by the I criterion over the workstation's task configurations.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from aimmcal.kinematics.fk import joint_jacobian
from aimmcal.kinematics.ik import inverse_kinematics
from aimmcal.kinematics.model import KinematicModel
from aimmcal.kinematics.sampling import singular_margin
from aimmcal.metrology.network import NetworkCalibration
from aimmcal.transforms import Array, invert
from aimmcal.workflow.stages.options import ProcedureOptions
from aimmcal.workflow.task import workstation_task_configurations
from aimmcal.workflow.workshop import Workshop, rotated, station_designs

__all__ = ["PLAN_COMPLIANCE", "Job", "designed_order", "plan_configurations", "station_jobs"]

#: One planned measurement: the station, the target's turn, the joint configuration to start from.
Job = tuple[str, int, Array]


def plan_configurations(
    controller: KinematicModel,
    T_world_tcp_goals: Array,
    rng: np.random.Generator,
    *,
    branches: int,
    seeds: int = 48,
    min_separation: float = 0.5,
    min_singular: float = 0.05,
    limit_margin: float = np.deg2rad(8.0),
) -> list[list[Array]]:
    """For each goal pose, up to ``branches`` distinct joint solutions of the controller's model.

    Random starts within the joint limits are solved in one batch; solutions at least
    ``limit_margin`` inside the joint limits (the guidance needs room to correct), away from
    singularities (:func:`aimmcal.kinematics.singular_margin`) and physically distinct — at least
    ``min_separation`` rad apart on some joint, revolute differences taken modulo 2π (q and
    q + 2π are the same arm pose) — are kept, most manipulable first.
    """
    lim = controller.joint_limits
    revolute = np.array([t == "revolute" for t in controller.joint_types])
    goals = np.asarray(T_world_tcp_goals, dtype=float).reshape(-1, 4, 4)
    n_goals = goals.shape[0]
    if n_goals == 0:
        return []
    # every goal's random starts in one IK batch (the draws are those of one draw per goal in turn)
    q0 = rng.uniform(lim[:, 0] * 0.9, lim[:, 1] * 0.9, size=(n_goals, seeds, controller.n_joints))
    ik = inverse_kinematics(
        controller, np.broadcast_to(goals[:, None], (n_goals, seeds, 4, 4)), q0, tol_mm=1e-3, tol_rad=1e-6, max_iterations=60
    )
    inside = ((ik.q >= lim[:, 0] + limit_margin) & (ik.q <= lim[:, 1] - limit_margin)).all(axis=-1)
    ok = ik.solved & inside  # (goals, seeds)
    margin = np.full(ok.shape, -np.inf)
    if ok.any():
        margin[ok] = singular_margin(controller, ik.q[ok])
    out: list[list[Array]] = []
    for g in range(n_goals):  # greedy choice among a goal's few good solutions
        good = ik.q[g][ok[g]]
        m = margin[g][ok[g]]
        chosen: list[Array] = []
        for i in np.argsort(-m):
            if m[i] < min_singular or len(chosen) >= branches:
                break
            d = good[i] - np.array(chosen).reshape(-1, controller.n_joints)
            d = np.where(revolute, np.angle(np.exp(1j * d)), d)  # q and q + 2π are the same arm pose
            if (np.abs(d).max(axis=1, initial=0.0) > min_separation).all():
                chosen.append(good[i])
        out.append(chosen)
    return out


def _station_goals(ws: Workshop, net: NetworkCalibration, stations: list[str]) -> Array:
    """The TCP goal ``T_world_tcp`` ``(S · rotations, 4, 4)`` of each station's nominal measuring pose
    at each target turn (station by station, turn by turn)."""
    goals = []
    for name in stations:
        st, tg = station_designs(ws)[name]
        T_ws = net.T_world_station[name].T
        goals += [
            T_ws @ st.T_station_target_nominal @ invert(rotated(invert(tg.T_target_tcp), k, ws.rotations))
            for k in range(ws.rotations)
        ]
    return np.array(goals).reshape(-1, 4, 4)


def interleaved(jobs: list[Job]) -> list[Job]:
    """The jobs with the stations interleaved (one configuration of each in turn), each station's in
    their order."""
    by_station: dict[str, list] = {}
    for job in jobs:
        by_station.setdefault(job[0], []).append(job)
    return [
        by_station[n][i] for i in range(max(map(len, by_station.values()), default=0)) for n in by_station if i < len(by_station[n])
    ]


def station_jobs(
    ws: Workshop, net: NetworkCalibration, controller: KinematicModel, workstation: str, rng: np.random.Generator, limit: int | None
) -> list[Job]:
    """Every planned measurement of a workstation: stations × target turns × IK branches.

    One IK batch for every goal (:func:`plan_configurations`, drawing from ``rng``). With a
    ``limit`` (few measurements) the stations are interleaved, so that the first ``limit``
    successful ones spread over every station that can be reached.
    """
    names = [spec.name for spec in ws.stations_at(workstation)]
    plans = plan_configurations(controller, _station_goals(ws, net, names), rng, branches=ws.branches)
    jobs = [(name, k, q) for i, name in enumerate(names) for k in range(ws.rotations) for q in plans[i * ws.rotations + k]]
    return jobs if limit is None else interleaved(jobs)


#: Joint compliance (rad/(N·m)) at which the designed plan evaluates the payload's columns: the order
#: of heavy arms' joints (stiffness 10⁶–10⁷ N·m/rad; Dumas et al. 2011), not a value of this arm.
PLAN_COMPLIANCE = 1e-7


def _candidate_covariances(
    ws: Workshop, net: NetworkCalibration, controller: KinematicModel, jobs: list[Job], arm_sigma_rad: float, visits: int
) -> tuple[Array, dict[str, Array]]:
    """Each candidate's own TCP covariance ``(K, 3, 3)`` (the stated sensor σ and the arm's
    repeatability prior ``σ_q² J_p J_pᵀ``, divided by ``visits``) and each station's shared pose
    covariance at its nominal measuring point (mm²)."""
    _, Jq = joint_jacobian(controller, np.array([q for _, _, q in jobs]))
    arm = arm_sigma_rad**2 * np.einsum("nij,nkj->nik", Jq[:, :3], Jq[:, :3])
    cov = np.empty((len(jobs), 3, 3))
    shared = {}
    for i, (name, _, _) in enumerate(jobs):
        st, tg = station_designs(ws)[name]
        if name not in shared:
            p = (st.T_station_target_nominal @ tg.T_target_tcp)[:3, 3]
            shared[name] = net.T_world_station[name].transform_points(p)[1]
        cov[i] = (arm[i] + np.eye(3) * float(np.mean(st.sigma)) ** 2) / visits
    return cov, shared


def _planned_model(controller: KinematicModel, q_pool: Array, payload: bool) -> tuple[KinematicModel, list[str] | None]:
    """The model the plan is designed for and its free parameters: with a documented load, the
    compliance terms (and the payload's centre of mass across the flange) the fit will try too."""
    if controller.load is None:
        return controller, None
    from aimmcal.identification.identifiability import analyze_identifiability

    joints = [j + 1 for j in range(1, controller.n_joints) if controller.joint_types[j] == "revolute"]
    cands = [*controller.geometric_parameter_names, *(f"joint{j}.c" for j in joints)]
    model = controller
    if payload and PLAN_COMPLIANCE > 0:
        # the payload's columns are c_j ∂τ_j/∂c, zero at the controller's c = 0: plan at a prior
        # compliance of the arm's class so the plan sees what the fit will identify
        model = controller.with_parameters({f"joint{j}.c": PLAN_COMPLIANCE for j in joints})
        cands += [n for n in controller.payload_parameter_names if n != "payload.z"]
    return model, list(analyze_identifiability(model, q_pool, candidates=cands).free)


def designed_order(
    ws: Workshop,
    net: NetworkCalibration,
    controller: KinematicModel,
    workstation: str,
    jobs: list[Job],
    opt: ProcedureOptions,
    visits: int,
) -> tuple[list[Job], dict]:
    """The jobs ordered (and cut) by the I-optimal plan over the workstation's task configurations,
    and the plan's log (``candidates``, ``chosen``, ``status``, ``predicted_rms_mm``).

    Each candidate's own TCP covariance before measuring: the stated sensor σ and the arm's
    repeatability prior, divided by ``visits``. What the candidates of one station share — the
    station's pose error from the network at its nominal measuring point — is planned as it is
    fitted (:func:`aimmcal.workflow.stages.weighting.covariance_components`): a translation offset
    per station, a nuisance parameter of the plan with that covariance as its prior, so a further
    candidate at an already measured station is worth less than one at a new station.
    """
    from aimmcal.design import select_design
    from aimmcal.design.criteria import design_problem

    q_pool = np.array([q for _, _, q in jobs])
    stations = list(dict.fromkeys(name for name, _, _ in jobs))
    cov, shared = _candidate_covariances(ws, net, controller, jobs, opt.arm_repeatability_urad * 1e-6, visits)
    task = workstation_task_configurations(ws, workstation, controller, np.random.default_rng(opt.seed + 7919))
    n = min(opt.budget or len(jobs), len(jobs))
    model, free = _planned_model(controller, q_pool, opt.payload)
    problem = _with_station_offsets(
        design_problem(model, q_pool, task_q=task, covariance_mm2=cov, free=free),
        [stations.index(name) for name, _, _ in jobs],
        [shared[s] for s in stations],
        np.linalg.inv(np.linalg.cholesky(cov)),
        stations,
    )
    d = select_design(problem, n, criterion="I", target_rms_mm=opt.measurement_target_mm)
    log = {
        "candidates": len(jobs),
        "chosen": len(d.indices),
        "status": d.status,
        "predicted_rms_mm": [float(v) for v in d.predicted_rms_mm],
    }
    return [jobs[i] for i in d.indices], log


def _with_station_offsets(problem, station_of: list[int], C_station: list[Array], Linv: Array, names: list[str]):
    """``problem`` with a translation offset per station (mm) as nuisance parameters: column block ``I``
    for the candidates of that station (whitened by ``Linv`` ``(K, 3, 3)``), prior information
    ``C_station⁻¹``, no weight in the task criterion."""
    K, _, p = problem.X.shape
    m = len(C_station)
    E = np.zeros((K, 3, 3 * m))
    for s in range(m):
        rows = np.flatnonzero(np.asarray(station_of) == s)
        E[rows, :, 3 * s : 3 * s + 3] = Linv[rows]
    M0 = np.zeros((p + 3 * m, p + 3 * m))
    M0[:p, :p] = problem.M0
    for s, C in enumerate(C_station):
        M0[p + 3 * s : p + 3 * s + 3, p + 3 * s : p + 3 * s + 3] = np.linalg.inv(C)
    W = np.zeros_like(M0)
    W[:p, :p] = problem.W
    task_J = np.concatenate([problem.task_J, np.zeros(problem.task_J.shape[:2] + (3 * m,))], axis=2)
    return replace(
        problem,
        X=np.concatenate([problem.X, E], axis=2),
        M0=M0,
        W=W,
        task_J=task_J,
        scale=np.concatenate([problem.scale, np.ones(3 * m)]),
        free=(*problem.free, *(f"station[{n}].{a}" for n in names for a in "xyz")),
    )
