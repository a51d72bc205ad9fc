"""Reproductions of the paper's experiments, and ours, in simulation (``aimmcal experiment …``)."""

from aimmcal._face import lazy_face

__all__, __getattr__, __dir__ = lazy_face(
    __name__,
    {
        "run_paper_experiment": "paper",
        "PaperExperiment": "paper",
        "run_network_experiment": "network",
        "NetworkExperiment": "network",
        "design_layout": "network",
        "run_base_station_experiment": "base_station",
        "BaseStationExperiment": "base_station",
        "run_guidance_experiment": "guidance",
        "GuidanceExperiment": "guidance",
        "run_closed_chain_experiment": "closed_chain",
        "sensitivity_cases": "sensitivity",
        "run_case": "sensitivity",
    },
)
