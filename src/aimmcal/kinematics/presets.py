"""Built-in robots.

``kuka-kr500``: the KUKA KR500 of Jian et al. (2021), Hayati model of Table 1 with the
world–base and tool of Table 2. The paper does not give joint limits; the limits here are
the KR 500 R2830 data-sheet ranges (A1 ±185°, A2 −130°…+20°, A3 −100°…+144°, A4 ±350°,
A5 ±120°, A6 ±350°) expressed in this model's joint variables. At q = 0 the upper arm is
vertical and the forearm horizontal (KUKA's A2 = −90°, A3 = +90°), and positive q2, q3 lower
the arm as positive A2, A3 do, so q2 = A2 + 90° and q3 = A3 − 90° (``docs/robots.md``).

``kuka-kr500-paper-truth``: the same structure with the "theoretical" (actual) values of
Table 3, used as the simulated truth of the paper's experiment. Table 3 lists no β for
joints other than 2, so those are 0.

``ur3e``, ``ur5e``, ``ur10e``, ``ur16e``: Universal Robots' published standard-DH tables
(universal-robots.com, "DH parameters for calculations of kinematics and dynamics"; equal to
``default_kinematics.yaml`` of UR's ROS 2 description), with α = π/2 stored as UR's controller
stores it (1.570796327), converted exactly to the Hayati form (same flange pose for every q),
joint limits ±360°, tool = flange. A factory ``calibration.conf`` adds UR's DH deltas to these.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from aimmcal.kinematics.model import JointSpec, KinematicModel

_deg = np.deg2rad

#: Joint limits of the KR500 in this model's joint variables (degrees), documented in docs/robots.md.
KR500_LIMITS_DEG = (
    (-185.0, 185.0),
    (-40.0, 110.0),
    (-190.0, 54.0),
    (-350.0, 350.0),
    (-120.0, 120.0),
    (-350.0, 350.0),
)

# Table 1: theta, d, a, alpha, beta (deg, mm).
_KR500_TABLE1 = (
    (0.0, 1045.0, 500.0, -90.0, 0.0),
    (-90.0, 0.0, 1300.0, 0.0, 0.0),
    (180.0, 0.0, 55.0, -90.0, 0.0),
    (0.0, -1025.0, 0.0, 90.0, 0.0),
    (0.0, 0.0, 0.0, -90.0, 0.0),
    (0.0, -290.0, 0.0, 180.0, 0.0),
)

# Table 3 "theoretical value": theta, d, a, alpha, beta (deg, mm).
_KR500_TABLE3 = (
    (-0.009, 1045.092, 500.103, -89.982, 0.0),
    (-90.045, 0.101, 1300.097, -0.096, -0.294),
    (180.061, 0.096, 55.108, -89.984, 0.0),
    (-0.026, -1024.887, 0.099, 89.915, 0.0),
    (-0.041, 0.082, 0.098, -89.960, 0.0),
    (-0.063, -289.902, 0.083, 180.069, 0.0),
)


def _kr500(name: str, table: tuple, base_xyz, base_deg, tool) -> KinematicModel:
    joints = [
        JointSpec(
            convention="hayati",
            type="revolute",
            values={"theta": _deg(t), "d": d, "a": a, "alpha": _deg(al), "beta": _deg(be)},
            limits=(float(_deg(lo)), float(_deg(hi))),
        )
        for (t, d, a, al, be), (lo, hi) in zip(table, KR500_LIMITS_DEG, strict=True)
    ]
    return KinematicModel.from_joints(name, joints, base=(*base_xyz, *_deg(base_deg)), tool=tool)


def kuka_kr500() -> KinematicModel:
    """Nominal KUKA KR500 of the paper (Tables 1–2), Hayati model, mm and rad."""
    return _kr500("kuka-kr500", _KR500_TABLE1, (3497.934, 4302.207, 520.342), (0.0, 0.0, 35.0), (150.0, 120.0, 200.0))


def kuka_kr500_paper_truth() -> KinematicModel:
    """The paper's "theoretical" KR500 (Table 3), used as simulated truth."""
    return _kr500("kuka-kr500-paper-truth", _KR500_TABLE3, (3500.0, 4300.0, 520.0), (0.023, 0.006, 34.985), (149.5, 120.3, 201.1))


#: UR's published DH (m): d1, a2, a3, d4, d5, d6; the other a, d are 0.
UR_DH_M = {
    "ur3e": (0.15185, -0.24355, -0.2132, 0.13105, 0.08535, 0.0921),
    "ur5e": (0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996),
    "ur10e": (0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655),
    "ur16e": (0.1807, -0.4784, -0.36, 0.17415, 0.11985, 0.11655),
}
#: UR's DH twist angles (rad) as the controller stores them (``urcontrol.conf`` [DH] alpha).
UR_ALPHA = (1.570796327, 0.0, 0.0, 1.570796327, -1.570796327, 0.0)
#: UR joint ranges: ±360° on every joint (rad).
UR_LIMITS = ((-2 * np.pi, 2 * np.pi),) * 6


def ur_dh_table(name: str) -> dict[str, tuple[float, ...]]:
    """UR's nominal standard-DH table of ``name`` as ``{"a", "d", "alpha", "theta"}`` (m, rad)."""
    d1, a2, a3, d4, d5, d6 = UR_DH_M[name]
    return {"a": (0.0, a2, a3, 0.0, 0.0, 0.0), "d": (d1, 0.0, 0.0, d4, d5, d6), "alpha": UR_ALPHA, "theta": (0.0,) * 6}


def universal_robot(name: str) -> KinematicModel:
    """Nominal UR arm ``name`` (``ur3e``, ``ur5e``, ``ur10e``, ``ur16e``) as a Hayati model (mm, rad).

    Examples
    --------
    >>> m = universal_robot("ur10e")
    >>> round(m["joint1.d"], 6), round(m["joint2.a"], 6), m.n_joints
    (180.7, -612.7, 6)
    """
    from aimmcal.kinematics.conventions import convert_convention, model_from_dh_table, ur_dh_rows

    t = ur_dh_table(name)
    rows = ur_dh_rows(t["a"], t["d"], t["alpha"], t["theta"], source=name)
    dh = model_from_dh_table(rows, convention="dh", name=name, joint_limits=UR_LIMITS, tool=(0.0,) * 6, source=name)
    return convert_convention(dh, "hayati", name=name)


PRESETS: dict[str, Callable[[], KinematicModel]] = {
    "kuka-kr500": kuka_kr500,
    "kuka-kr500-paper-truth": kuka_kr500_paper_truth,
    **{ur: (lambda ur=ur: universal_robot(ur)) for ur in UR_DH_M},
}
