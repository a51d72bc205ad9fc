"""A workstation's task poses: where the calibration has to hold.

A machining cell needs its accuracy over the part, not over the whole joint space. A workstation
of the workshop file may give its ``task_volume`` — the part's box, ``{min: [x, y, z], max: [x,
y, z]}`` in mm, in the frame of the workstation's nominal parking pose (``workstations[].platform``)
— and the task poses are then configurations whose TCP lies in that box (by the controller's model,
the only one the procedure has), orientations as the arm reaches them. Without a task volume
they are drawn over the whole joint space. Both are drawn with a 5° margin to the joint
limits, so the compensation has room (:data:`TASK_LIMIT_MARGIN_RAD`).

The twin scores the calibration on the task poses and, for comparison, on configurations over the
whole joint space (``joint_space`` of the results JSON): the base stations sit around the part, so
far outside it the calibration is an extrapolation (docs/workshop.md, "Task volume").
"""

from __future__ import annotations

import numpy as np

from aimmcal.errors import DataError
from aimmcal.kinematics.fk import tcp_position
from aimmcal.kinematics.model import KinematicModel
from aimmcal.kinematics.sampling import sample_configurations
from aimmcal.transforms import Array
from aimmcal.workflow.workshop import Workshop

__all__ = [
    "TASK_LIMIT_MARGIN_RAD",
    "check_task_volumes",
    "in_task_box",
    "joint_space_configurations",
    "task_configurations",
    "workstation_task_configurations",
]

#: Distance of the task poses to the joint limits (rad).
TASK_LIMIT_MARGIN_RAD = np.deg2rad(5.0)
#: Rounds of rejection sampling before a task volume is declared out of reach.
MAX_ROUNDS = 60


def _limits(model: KinematicModel) -> Array:
    return model.joint_limits + TASK_LIMIT_MARGIN_RAD * np.array([1.0, -1.0])


def joint_space_configurations(model: KinematicModel, n: int, rng: np.random.Generator) -> Array:
    """``n`` configurations over the whole joint space (5° inside the limits), ``(n, n_joints)``."""
    return sample_configurations(model, n, rng, limits=_limits(model))


def in_task_box(p_world: Array, T_world_platform: Array, box_platform: Array) -> Array:
    """Whether each world point ``(N, 3)`` lies in the box ``(2, 3)`` given in the platform frame."""
    p = (np.asarray(p_world, float) - T_world_platform[:3, 3]) @ T_world_platform[:3, :3]
    return np.all((p >= box_platform[0]) & (p <= box_platform[1]), axis=-1)


def task_configurations(
    model: KinematicModel,
    n: int,
    rng: np.random.Generator,
    *,
    T_world_platform: Array,
    box_platform: Array | None,
    where: str = "task_volume",
) -> Array:
    """``n`` task configurations of a workstation, ``(n, n_joints)``.

    ``box_platform`` None: :func:`joint_space_configurations`. Otherwise configurations drawn
    over the joint space in batches and kept when the TCP of ``model`` (its base where the arm
    stands) lies in the box; a box the arm does not reach is a :class:`DataError` naming ``where``.
    """
    if box_platform is None:
        return joint_space_configurations(model, n, rng)
    kept: list[Array] = []
    count = 0
    batch = max(20 * n, 1000)
    for _ in range(MAX_ROUNDS):
        q = sample_configurations(model, batch, rng, limits=_limits(model))
        q = q[in_task_box(tcp_position(model, q), T_world_platform, box_platform)]
        kept.append(q)
        count += len(q)
        if count >= n:
            return np.concatenate(kept)[:n]
    raise DataError(
        f"only {count} of {n} task poses found in {MAX_ROUNDS * batch} configurations: "
        "the arm hardly reaches the box (mm, platform frame of the parking pose)",
        source=where,
    )


def workstation_task_configurations(
    ws: Workshop, workstation: str, model: KinematicModel, rng: np.random.Generator, n: int | None = None
) -> Array:
    """The task configurations of ``model`` at a workstation of ``ws`` (:func:`task_configurations`
    in its task volume, if it has one; ``n`` default its ``task_poses``)."""
    spec = ws.workstation(workstation)
    return task_configurations(
        model,
        spec.task_poses if n is None else n,
        rng,
        T_world_platform=spec.T_world_platform,
        box_platform=spec.task_box_platform,
        where=f"{ws.source}: workstation {workstation}: task_volume",
    )


def check_task_volumes(ws: Workshop) -> None:
    """Refuse, before any device is used, a task volume the arm cannot reach from the workstation's
    nominal parking pose (:class:`~aimmcal.errors.DataError` naming the workstation). Its own
    generator: the procedure's random stream is not touched."""
    for spec in ws.workstations:
        if spec.task_box_platform is not None:
            model = ws.robot.with_base(spec.T_world_platform @ ws.T_platform_base)
            workstation_task_configurations(ws, spec.name, model, np.random.default_rng(0), 1)
