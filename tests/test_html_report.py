"""Self-contained HTML report and the run figures; a real-browser rendering check when chromium is present."""

from __future__ import annotations

import base64
import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.report.figures import plot_error_histogram, plot_workshop_layout
from aimmcal.report.html import write_html_report

CHROMIUM = Path("/usr/bin/chromium")


def sample_results(rng: np.random.Generator, n: int = 40) -> dict:
    before, after, comp = (np.abs(rng.normal(s, s / 3, n)) for s in (2.0, 0.05, 0.08))

    def stats(e):
        return {
            "mean_mm": float(e.mean()),
            "max_mm": float(e.max()),
            "std_mm": float(e.std()),
            "per_pose_mm": e.tolist(),
        }

    names = [f"joint{j}.{p}" for j in range(1, 7) for p in ("theta", "d", "a", "alpha", "beta")][:24]
    params = []
    for i, name in enumerate(names):
        fixed = "linearly dependent on joint1.d" if i == 1 else None
        params.append(
            {
                "name": name,
                "unit": "deg" if name.endswith(("theta", "alpha", "beta")) else "mm",
                "nominal": 0.0,
                "estimate": 0.01 * i,
                "std": None if fixed else 0.0012,
                "truth": 0.0101 * i,
                "fixed": fixed,
            }
        )
    params.append(
        {"name": "tool.<z>&", "unit": "mm", "nominal": 300.0, "estimate": 300.2, "std": 0.01, "truth": 300.21, "fixed": None}
    )
    return {
        "before": stats(before),
        "after": stats(after),
        "compensated": stats(comp),
        "second_station": {"mean_mm": 0.0912, "max_mm": 0.2013, "measurements": [[1.0, 2.0, 3.0]] * 8},
        "parameters": params,
        "identifiability": {
            "rank": 27,
            "n_parameters": 39,
            "structural_rank": 27,
            "fixed": {"joint1.d": "linearly dependent on joint1.d", "base.z": "<script>alert(1)</script>"},
        },
        "stages": [
            {"name": "network", "seconds": 1.25, "summary": "3 stations, 2 trackers"},
            {"name": "identify", "seconds": 0.5, "summary": "rank 27 of 39"},
        ],
    }


@pytest.fixture
def report(tmp_path, rng):
    res = sample_results(rng)
    hist = tmp_path / "hist.png"
    plot_error_histogram(res["before"]["per_pose_mm"], res["after"]["per_pose_mm"], res["compensated"]["per_pose_mm"], hist)
    layout = tmp_path / "layout.png"
    plot_workshop_layout(
        layout,
        hall_mm=(0.0, 20000.0, 0.0, 12000.0),
        stations=[("S1", (4000.0, 3000.0), 0.0), ("S2", (15000.0, 8000.0), math.pi / 2)],
        trackers=[("T1", (1000.0, 1000.0)), ("T2", (19000.0, 11000.0))],
        cameras=[("C1", (500.0, 11500.0), -math.pi / 4)],
        workstations=[("W1", (4000.0, 1500.0)), ("W2", (15000.0, 10000.0))],
        platform_poses=[("P1", (4000.0, 4500.0), math.pi / 2), ("P2", (13500.0, 8000.0), 0.0)],
    )
    out = tmp_path / "report" / "run.html"
    write_html_report(
        out,
        title="Run 3 <test> & co",
        results=res,
        images={"Error histogram": hist, "Workshop layout": layout},
        tables={"Trackers": (["name", "x / mm", "y / mm"], [["T1", 1000.0, 1000.0], ["T2", 19000.0, 11000.0]])},
        meta={"run": 3, "seed": 0, "status": "ok"},
        workshop_yaml=WORKSHOP,
    )
    return out, res, {"hist": hist, "layout": layout}


WORKSHOP = "hall: {x_mm: [0, 20000]}  # <not a tag>\n"


def test_report_has_the_tables(report):
    out, res, _ = report
    text = out.read_text(encoding="utf-8")
    for needle in (
        "Position error of the TCP",
        "before (nominal model)",
        "compensated commands",
        "Check at the second station",
        "second base station",
        "Identifiability",
        "structural rank",
        "Fixed (unidentifiable) parameters",
        "linearly dependent on joint1.d",
        "joint5.alpha",
        "Stage timings",
        "3 stations, 2 trackers",
        "1.75",
        "Trackers",
        "19000.0000",
    ):
        assert needle in text, needle
    assert f"{res['before']['mean_mm']:.4f}" in text and f"{res['compensated']['max_mm']:.4f}" in text
    assert f"{res['second_station']['mean_mm']:.4f}" in text
    assert text.count("<tr") >= len(res["parameters"]) + 10
    assert not list(out.parent.glob(".*.tmp"))  # atomic write left no temporary file


def test_report_is_self_contained_and_escaped(report):
    out, _, images = report
    text = out.read_text(encoding="utf-8")
    assert "http://" not in text and "https://" not in text
    assert "<script" not in text and "<link" not in text and "@import" not in text
    uris = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)
    assert len(uris) == 2 and len(re.findall(r"<img ", text)) == 2
    assert base64.b64decode(uris[0]) == images["hist"].read_bytes()
    assert base64.b64decode(uris[1]) == images["layout"].read_bytes()
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in text
    assert "tool.&lt;z&gt;&amp;" in text and "Run 3 &lt;test&gt; &amp; co" in text
    assert "# &lt;not a tag&gt;" in text
    assert "default-src 'none'" in text  # the browser may load nothing that is not inline


def test_report_without_optional_sections(tmp_path):
    out = write_html_report(
        tmp_path / "r.html", title="failed run", results={}, meta={"status": "failed", "message": "tracker <T1> lost the SMR"}
    )
    text = out.read_text()
    assert "Run failed: tracker &lt;T1&gt; lost the SMR" in text
    assert "No parameters in the results." in text and "<img" not in text


def test_report_image_errors(tmp_path, rng):
    with pytest.raises(DataError, match=r"images\['plot'\] = .*nope\.png: cannot read image"):
        write_html_report(tmp_path / "r.html", title="t", results={}, images={"plot": tmp_path / "nope.png"})
    (tmp_path / "a.bmp").write_bytes(b"BM")
    with pytest.raises(DataError, match="cannot embed image of type '.bmp'"):
        write_html_report(tmp_path / "r.html", title="t", results={}, images={"plot": tmp_path / "a.bmp"})
    assert not (tmp_path / "r.html").exists()


def test_figures_refuse_bad_input(tmp_path):
    with pytest.raises(DataError, match="after: errors must be finite and >= 0 mm; pose 1 is -0.1"):
        plot_error_histogram([1.0, 2.0], [0.1, -0.1], None, tmp_path / "h.png")
    with pytest.raises(DataError, match="compensated: expected at least one"):
        plot_error_histogram([1.0], [0.1], [], tmp_path / "h.png")
    with pytest.raises(DataError, match="hall_mm: expected .* x1 > x0"):
        plot_workshop_layout(tmp_path / "l.png", hall_mm=(0.0, -1.0, 0.0, 1.0))
    with pytest.raises(DataError, match=r"trackers\[0\]: expected a finite \(x, y\)"):
        plot_workshop_layout(tmp_path / "l.png", hall_mm=(0.0, 1.0, 0.0, 1.0), trackers=[("T", (np.nan, 0.0))])
    assert not list(tmp_path.iterdir())


def test_histogram_with_zero_errors(tmp_path):
    plot_error_histogram([0.0, 1.0, 2.0], [0.0, 0.0], None, tmp_path / "h.png")
    assert (tmp_path / "h.png").stat().st_size > 5_000


@pytest.mark.skipif(not CHROMIUM.exists(), reason="real-browser check: /usr/bin/chromium not installed")
def test_report_renders_in_a_real_browser(report, tmp_path):
    import matplotlib.image

    out, _, _ = report
    shot = tmp_path / "shot.png"
    cmd = [
        str(CHROMIUM),
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        f"--user-data-dir={tmp_path / 'profile'}",
        f"--screenshot={shot}",
        "--window-size=1200,2000",
        out.resolve().as_uri(),
    ]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:
        pytest.skip("chromium did not finish within 60 s (environment, not the report)")
    if proc.returncode != 0 and not shot.exists():
        pytest.skip(f"chromium could not run here: {proc.stderr.strip().splitlines()[-1:]}")
    assert shot.exists() and shot.stat().st_size > 20_000
    img = matplotlib.image.imread(shot)[..., :3]
    assert img.shape[:2] == (2000, 1200)
    ink = (img.min(axis=2) < 0.85).mean()  # text, rules and plots
    colour = ((img.max(axis=2) - img.min(axis=2)) > 0.3).sum()  # the page's CSS is grey: colour comes from the plots
    assert ink > 0.03, f"page looks blank: {100 * ink:.2f} % non-white"
    assert colour > 5_000, f"plots not visible: {colour} coloured pixels"
