"""Kinematic model (Hayati / DH / MDH as data), forward kinematics, Jacobians, IK, joint compliance (robot files: io)."""

from aimmcal.kinematics.compliance import (
    LoadModel,
    compliance_deflection_mm,
    effective_joints,
    gravity_torque_jacobian,
    gravity_torques,
)
from aimmcal.kinematics.fk import (
    chain_transform,
    forward_kinematics,
    identification_jacobian,
    joint_jacobian,
    tcp_position,
)
from aimmcal.kinematics.ik import IKResult, IKSolution, ik_branch, inverse_kinematics, solve_ik
from aimmcal.kinematics.model import Element, JointSpec, KinematicModel
from aimmcal.kinematics.presets import PRESETS, kuka_kr500, kuka_kr500_paper_truth
from aimmcal.kinematics.sampling import sample_configurations, singular_margin

__all__ = [
    "PRESETS",
    "Element",
    "IKResult",
    "IKSolution",
    "JointSpec",
    "KinematicModel",
    "LoadModel",
    "chain_transform",
    "compliance_deflection_mm",
    "effective_joints",
    "forward_kinematics",
    "gravity_torque_jacobian",
    "gravity_torques",
    "identification_jacobian",
    "ik_branch",
    "inverse_kinematics",
    "joint_jacobian",
    "kuka_kr500",
    "kuka_kr500_paper_truth",
    "sample_configurations",
    "singular_margin",
    "solve_ik",
    "tcp_position",
]
