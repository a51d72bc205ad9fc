"""``aimmcal experiment guidance``: the end-to-end Monte Carlo through the command line."""

from __future__ import annotations

import json

from aimmcal.cli import main


def test_guidance_command(tmp_path):
    p = tmp_path / "g.json"
    out = tmp_path / "out"
    assert (
        main(
            ["experiment", "guidance", "--trials", "50", "--seed", "1", "--render-trials", "1", "--json", str(p), "--out", str(out)]
        )
        == 0
    )
    s = json.loads(p.read_text())
    for key in ("platform_error_mm", "marker_error_mm", "iterations"):
        assert {"mean", "max"} <= set(s[key])
    assert s["trials"] == 50
    assert s["success_rate"] >= 0.98
    assert s["platform_error_mm"]["max"] <= 10.0
    assert s["iterations"]["mean"] <= 3.0
    assert s["marker_1m"]["error_mm"]["max"] <= 1.0
    assert (out / "guidance_ccd_example.png").stat().st_size > 10_000


def test_guidance_command_bad_option():
    assert main(["experiment", "guidance", "--trials", "0"]) == 2
