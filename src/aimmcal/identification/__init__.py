"""Identification of calibration parameters: closed forms and nonlinear least squares.

:func:`identify_joint` (the joint GLS fit with the analytic Jacobian), :func:`identify_paper` (the
paper's two-stage method), :func:`solve_axyb` (AX=YB), :func:`analyze_identifiability`,
:func:`check_plausibility` (the gate every fit passes), the χ² test :class:`VarianceFactorTest` and
variance components, :func:`calibrate` (the file-to-result pipeline), closed chains
(:func:`identify_chain`) and the recursive update of a shift.
"""

from aimmcal._face import lazy_face

__all__, __getattr__, __dir__ = lazy_face(
    __name__,
    {
        "Measurements": "data",
        "CalibrationResult": "fit",
        "identify_joint": "fit",
        "covariance_from_jacobian": "fit",
        "identify_paper": "paper",
        "AXYBResult": "axyb",
        "solve_axyb": "axyb",
        "refine_axyb": "axyb",
        "BaseToolFit": "base_tool",
        "fit_base_tool_positions": "base_tool",
        "IdentifiabilityReport": "identifiability",
        "FixedParameter": "identifiability",
        "analyze_identifiability": "identifiability",
        "PlausibilityLimits": "plausibility",
        "PlausibilityVerdict": "plausibility",
        "check_plausibility": "plausibility",
        "VarianceComponents": "variance",
        "VarianceFactorTest": "variance",
        "estimate_variance_components": "variance",
        "variance_factor_test": "variance",
        "CalibrationRun": "pipeline",
        "calibrate": "pipeline",
        "split_measurements": "pipeline",
        "identify_pose": "pose",
        "ChainMeasurements": "chain",
        "ChainCalibrationResult": "chain",
        "identify_chain": "chain",
        "analyze_loop_identifiability": "chain",
        "RecursiveState": "recursive",
        "recursive_update": "recursive",
        "parameter_rows": "parameter_table",
    },
)
