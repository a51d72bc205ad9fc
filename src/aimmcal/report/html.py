"""A self-contained HTML report of one calibration run.

One file, no external resources: images are embedded as ``data:`` URIs (base64), the CSS is
inline, there is no script, and a ``Content-Security-Policy`` meta tag forbids the browser to
load anything else. Every piece of text from the results is HTML-escaped. The file is written
atomically.
"""

from __future__ import annotations

import base64
import html
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from aimmcal.errors import DataError
from aimmcal.io.atomic import atomic_write_text

__all__ = ["render_html_report", "write_html_report"]

_MIME = {
    ".png": "image/png",
    ".jpg": "image/jpeg",
    ".jpeg": "image/jpeg",
    ".gif": "image/gif",
    ".webp": "image/webp",
    ".svg": "image/svg+xml",
}

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 24px auto; max-width: 1150px;
       color: #1b1b1b; background: #fff; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
h2 { font-size: 1.2em; border-bottom: 1px solid #ccc; padding-bottom: 3px; margin-top: 1.6em; }
.meta { color: #555; margin: 0 0 1em 0; }
.meta span { margin-right: 1.5em; }
table { border-collapse: collapse; margin: 0.5em 0 1em 0; font-size: 0.9em; }
caption { text-align: left; font-weight: 600; padding: 4px 0; }
th, td { border: 1px solid #d0d0d0; padding: 3px 8px; }
th { background: #f0f0f0; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; font-family: ui-monospace, Menlo, Consolas, monospace; }
tr.fixed td { color: #777; }
.figs { display: grid; grid-template-columns: repeat(auto-fill, minmax(520px, 1fr)); gap: 16px; }
figure { margin: 0; border: 1px solid #ddd; padding: 6px; }
figure img { width: 100%; height: auto; display: block; }
figcaption { font-size: 0.85em; color: #444; padding-top: 4px; }
pre { background: #f6f6f6; padding: 8px; overflow-x: auto; font-size: 0.85em; }
.failed { color: #a00; font-weight: 600; }
"""


def _e(value: object) -> str:
    return html.escape(str(value), quote=True)


def _num(v: object, digits: int = 4) -> str:
    """A number as plain (unescaped) text: fixed decimals for floats, ``—`` for None."""
    if v is None:
        return "—"
    if isinstance(v, (bool, int)):
        return str(v)
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return str(v)
    if math.isnan(f):
        return "NaN"
    if math.isinf(f):
        return "∞" if f > 0 else "−∞"
    return f"{f:.{digits}f}"


def _table(
    columns: Sequence[str],
    rows: Sequence[Sequence[object]],
    *,
    caption: str | None = None,
    numeric: Sequence[bool] | None = None,
    row_classes: Sequence[str] | None = None,
) -> str:
    """An HTML table. Every cell is escaped here (and only here); int/float cells are formatted with :func:`_num`."""
    out = ["<table>"]
    if caption:
        out.append(f"<caption>{_e(caption)}</caption>")
    out.append("<thead><tr>" + "".join(f"<th>{_e(c)}</th>" for c in columns) + "</tr></thead><tbody>")
    for i, row in enumerate(rows):
        cls = f' class="{_e(row_classes[i])}"' if row_classes and row_classes[i] else ""
        cells = []
        for j, cell in enumerate(row):
            is_num = numeric[j] if numeric is not None and j < len(numeric) else isinstance(cell, (int, float))
            text = _e(_num(cell) if isinstance(cell, (int, float)) and not isinstance(cell, bool) else "" if cell is None else cell)
            cells.append(f'<td class="num">{text}</td>' if is_num else f"<td>{text}</td>")
        out.append(f"<tr{cls}>" + "".join(cells) + "</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def _error_section(results: Mapping) -> str:
    rows = []
    labels = {"before": "before (nominal model)", "after": "after (identified model)", "compensated": "compensated commands"}
    for key, lab in labels.items():
        s = results.get(key)
        if isinstance(s, Mapping):
            pp = s.get("per_pose_mm")
            n = len(pp) if hasattr(pp, "__len__") and not isinstance(pp, str) else None
            rows.append([lab, _num(s.get("mean_mm")), _num(s.get("max_mm")), _num(s.get("std_mm")), "—" if n is None else str(n)])
    parts = []
    if rows:
        parts.append(
            _table(
                ["", "mean / mm", "max / mm", "std / mm", "poses"],
                rows,
                caption="Position error of the TCP",
                numeric=[False, True, True, True, True],
            )
        )
        reduction = _reduction(results)
        if reduction is not None:
            parts.append(f'<p class="reduction">Mean error reduced by <b>{100 * reduction:.1f} %</b> (1 − after / before).</p>')
    second = results.get("second_station")
    if isinstance(second, Mapping):
        meas = second.get("measurements")
        n = len(meas) if hasattr(meas, "__len__") and not isinstance(meas, str) else meas
        parts.append(
            _table(
                ["", "mean / mm", "max / mm", "measurements"],
                [["second base station", _num(second.get("mean_mm")), _num(second.get("max_mm")), "—" if n is None else n]],
                caption="Check at the second station",
                numeric=[False, True, True, True],
            )
        )
    return "\n".join(parts) if parts else "<p>No error statistics in the results.</p>"


def _reduction(results: Mapping) -> float | None:
    """``results["reduction"]``, else ``1 − after.mean / before.mean``; None when neither is there."""
    r = results.get("reduction")
    if isinstance(r, (int, float)) and math.isfinite(r):
        return float(r)
    b, a = results.get("before"), results.get("after")
    if isinstance(b, Mapping) and isinstance(a, Mapping):
        bm, am = b.get("mean_mm"), a.get("mean_mm")
        if isinstance(bm, (int, float)) and isinstance(am, (int, float)) and bm > 0 and math.isfinite(am):
            return 1.0 - am / bm
    return None


def _identifiability_section(results: Mapping) -> str:
    ident = results.get("identifiability")
    if not isinstance(ident, Mapping):
        return "<p>No identifiability information in the results.</p>"
    summary = _table(
        ["rank", "parameters", "structural rank", "fixed"],
        [
            [
                ident.get("rank", "—"),
                ident.get("n_parameters", "—"),
                ident.get("structural_rank", "—"),
                len(ident.get("fixed") or {}),
            ]
        ],
        numeric=[True, True, True, True],
    )
    fixed = ident.get("fixed") or {}
    if isinstance(fixed, Mapping) and fixed:
        body = _table(
            ["parameter", "why it is fixed"],
            [[k, v] for k, v in fixed.items()],
            caption="Fixed (unidentifiable) parameters",
            numeric=[False, False],
        )
    else:
        body = "<p>No parameter is fixed.</p>"
    return summary + "\n" + body


def _parameter_section(results: Mapping) -> str:
    params = results.get("parameters")
    if not params:
        return "<p>No parameters in the results.</p>"
    reasons = {}
    ident = results.get("identifiability")
    if isinstance(ident, Mapping) and isinstance(ident.get("fixed"), Mapping):
        reasons = ident["fixed"]
    has_truth = any(p.get("truth") is not None for p in params)
    cols = ["parameter", "unit", "nominal", "estimate", "± std"]
    if has_truth:
        cols += ["truth", "estimate − truth"]
    cols.append("fixed — why")
    rows, classes = [], []
    for p in params:
        fixed = p.get("fixed")
        name = p.get("name", "")
        if fixed is True:
            why = reasons.get(name, "fixed")
        elif fixed in (None, False):
            why = ""
        else:
            why = str(fixed)
        row = [name, p.get("unit", ""), _num(p.get("nominal")), _num(p.get("estimate")), _num(p.get("std"), 5)]
        if has_truth:
            est, tru = p.get("estimate"), p.get("truth")
            diff = est - tru if isinstance(est, (int, float)) and isinstance(tru, (int, float)) else None
            row += [_num(tru), _num(diff, 5)]
        row.append(why)
        rows.append(row)
        classes.append("fixed" if why else "")
    numeric = [False, False, True, True, True] + ([True, True] if has_truth else []) + [False]
    return _table(cols, rows, numeric=numeric, row_classes=classes)


def _stages_section(results: Mapping) -> str:
    stages = results.get("stages")
    if not stages:
        return "<p>No stage timings in the results.</p>"
    rows = [[s.get("name", ""), _num(s.get("seconds"), 2), s.get("summary", "")] for s in stages]
    total = sum(float(s.get("seconds") or 0.0) for s in stages)
    rows.append(["total", _num(total, 2), ""])
    return _table(["stage", "seconds", "summary"], rows, numeric=[False, True, False])


def _image_uri(path: str | os.PathLike[str], name: str) -> str:
    p = Path(path)
    mime = _MIME.get(p.suffix.lower())
    if mime is None:
        raise DataError(
            f"cannot embed image of type {p.suffix or '(none)'!r}; expected one of {sorted(_MIME)}",
            source=f"images[{name!r}] = {p}",
        )
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise DataError(f"cannot read image ({exc.strerror})", source=f"images[{name!r}] = {p}") from exc
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


def _user_table(caption: str, table: object) -> str:
    if isinstance(table, Mapping):
        columns, rows = table.get("columns"), table.get("rows")
    else:
        try:
            columns, rows = table  # type: ignore[misc]
        except (TypeError, ValueError):
            columns = rows = None
    if columns is None or rows is None:
        raise DataError("expected (columns, rows) or {'columns': ..., 'rows': ...}", source=f"tables[{caption!r}]")
    return _table(list(columns), [list(r) for r in rows], caption=caption)


def render_html_report(
    *,
    title: str,
    results: Mapping,
    images: Mapping[str, str | os.PathLike[str]] | None = None,
    tables: Mapping[str, object] | None = None,
    meta: Mapping[str, object] | None = None,
    workshop_yaml: str | None = None,
) -> str:
    """The report as an HTML string (see :func:`write_html_report`)."""
    if not isinstance(results, Mapping):
        raise DataError(f"expected a mapping (dict), got {type(results).__name__}", source="results")
    figs = []
    for name, p in (images or {}).items():
        figs.append(f'<figure><img src="{_image_uri(p, name)}" alt="{_e(name)}"><figcaption>{_e(name)}</figcaption></figure>')
    meta_html = "".join(f"<span><b>{_e(k)}</b>: {_e(v)}</span>" for k, v in (meta or {}).items())
    status = (meta or {}).get("status")
    body = [
        f"<h1>{_e(title)}</h1>",
        f'<p class="meta">{meta_html}</p>' if meta_html else "",
        f'<p class="failed">Run failed: {_e((meta or {}).get("message", ""))}</p>' if status == "failed" else "",
        '<section id="errors"><h2>Position errors</h2>',
        _error_section(results),
        "</section>",
    ]
    if figs:
        body += ['<section id="plots"><h2>Plots</h2><div class="figs">', *figs, "</div></section>"]
    body += [
        '<section id="identifiability"><h2>Identifiability</h2>',
        _identifiability_section(results),
        "</section>",
        '<section id="parameters"><h2>Parameters</h2>',
        _parameter_section(results),
        "</section>",
        '<section id="stages"><h2>Stage timings</h2>',
        _stages_section(results),
        "</section>",
    ]
    if tables:
        body += ['<section id="tables"><h2>Further tables</h2>', *(_user_table(c, t) for c, t in tables.items()), "</section>"]
    if workshop_yaml is not None:
        body += [
            '<section id="workshop"><h2>Workshop description</h2><details><summary>YAML</summary>',
            f"<pre>{_e(workshop_yaml)}</pre></details></section>",
        ]
    return "\n".join(
        [
            "<!DOCTYPE html>",
            '<html lang="en"><head><meta charset="utf-8">',
            '<meta http-equiv="Content-Security-Policy" '
            "content=\"default-src 'none'; img-src data:; style-src 'unsafe-inline'\">",
            '<meta name="viewport" content="width=device-width, initial-scale=1">',
            f"<title>{_e(title)}</title>",
            f"<style>{_CSS}</style>",
            "</head><body>",
            *[b for b in body if b],
            "</body></html>",
            "",
        ]
    )


def write_html_report(
    path: str | os.PathLike[str],
    *,
    title: str,
    results: Mapping,
    images: Mapping[str, str | os.PathLike[str]] | None = None,
    tables: Mapping[str, object] | None = None,
    meta: Mapping[str, object] | None = None,
    workshop_yaml: str | None = None,
) -> Path:
    """Write a self-contained HTML report of one run; return its path.

    Parameters
    ----------
    path : path-like
        The ``.html`` file (written atomically; its folder is created).
    title : str
    results : mapping
        The run's results document: ``before``, ``after``, ``compensated`` ({mean_mm, max_mm,
        std_mm, per_pose_mm}), ``second_station`` ({mean_mm, max_mm, measurements}),
        ``parameters`` (rows {name, unit, nominal, estimate, std, truth, fixed}), ``identifiability``
        ({rank, n_parameters, structural_rank, fixed: {name: reason}}), ``stages`` ([{name,
        seconds, summary}]). Missing sections are reported as missing, not as an error.
    images : mapping of caption to path, optional
        Plot files (PNG, JPEG, GIF, WebP or SVG) embedded as base64 ``data:`` URIs, in order.
    tables : mapping of caption to (columns, rows), optional
        Further tables; rows are sequences of cells (numbers are shown with 4 decimals).
    meta : mapping of str to object, optional
        Header line, e.g. ``{"run": 3, "seed": 0, "time (UTC)": ..., "status": "ok"}``; with
        ``status == "failed"`` the ``message`` entry is shown as the cause.
    workshop_yaml : str, optional
        Shown verbatim in a collapsed block.

    Raises
    ------
    DataError
        An image that cannot be read or has an unknown type, or a malformed extra table.
    """
    text = render_html_report(title=title, results=results, images=images, tables=tables, meta=meta, workshop_yaml=workshop_yaml)
    atomic_write_text(path, text)
    return Path(path)
