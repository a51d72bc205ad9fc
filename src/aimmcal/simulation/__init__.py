"""The truth's wing: the digital twin and everything that knows the as-built world.

:class:`DigitalTwin` (devices that report what real ones would, :meth:`DigitalTwin.devices`), the
error budget (:class:`ErrorBudget`, profiles ``ideal``/``paper-spec``/``paper-max``), the as-built
arm, stations and trackers, image rendering, the simulated shift, and the scorer (:func:`score`),
the only reader of the truth after a run. Nothing of the procedure imports this package.
"""

from aimmcal._face import lazy_face

__all__, __getattr__, __dir__ = lazy_face(
    __name__,
    {
        "DigitalTwin": "twin",
        "AsBuiltWorld": "twin",
        "draw_as_built": "twin",
        "serve": "twin",
        "ErrorBudget": "budget",
        "budget_from_dict": "budget",
        "Simulation": "workshop",
        "load_workshop_and_simulation": "workshop",
        "AsBuiltArm": "arm",
        "Scores": "scoring",
        "score": "scoring",
        "ShiftTwin": "shift",
        "simulate_shift": "shift",
        "run_shift": "shift",
        "calibrate_shift": "shift",
        "render_planar": "render",
        "simulate_distance_readings": "trackers",
        "as_built_station": "stations",
        "as_built_target": "stations",
        "simulate_sensor_readings": "stations",
        "measure_tcp": "tcp",
        "SimulatedCell": "vision",
        "IntrinsicsUncertainty": "camera_errors",
        "MountingTolerance": "camera_errors",
        "IRPlatformError": "camera_errors",
        "ir_platform_error": "camera_errors",
    },
)
