"""Options several commands share."""

from __future__ import annotations

import click


def controller_calibration_option(
    flag: str = "--controller-calibration", dest: str = "controller_calibration", robot_flag: str = "--robot"
):
    """``--controller-calibration FILE``: a UR ``calibration.conf`` added to ``robot_flag``'s UR arm."""
    return click.option(
        flag,
        dest,
        type=click.Path(dir_okay=False),
        default=None,
        help=f"UR calibration.conf: its DH deltas are added to the UR arm of {robot_flag} "
        "(a UR preset such as ur10e, or a robot file with UR's DH joints; docs/controllers.md).",
    )
