"""A report as one JSON-able dict, and written to a folder as CSV + PNG + one HTML page."""

from __future__ import annotations

import csv
import html
import io
from collections.abc import Sequence
from pathlib import Path

from server.report.comparison import comparison_tables
from server.report.plots import PLOTS, plot_png
from server.report.record import SessionRecord
from server.report.tables import Table, all_tables


def report_tables(sessions: Sequence[SessionRecord], seed: int = 0) -> list[Table]:
    return [*all_tables(sessions), *comparison_tables(sessions, seed)]


def report_dict(sessions: Sequence[SessionRecord], seed: int = 0) -> dict:
    return {
        "sessions": [s.id for s in sessions],
        "tables": [t.as_dict() for t in report_tables(sessions, seed)],
        "plots": list(PLOTS),
    }


def cell(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def table_csv(table: Table) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(table.columns)
    for row in table.rows:
        writer.writerow([cell(row.get(c)) for c in table.columns])
    return buffer.getvalue()


def _html_table(table: Table) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in table.columns)
    body = (
        "".join(
            "<tr>" + "".join(f"<td>{html.escape(cell(row.get(c)))}</td>" for c in table.columns) + "</tr>"
            for row in table.rows
        )
        or f'<tr><td colspan="{len(table.columns)}">no data</td></tr>'
    )
    return (
        f'<section id="{table.name}"><h2>{html.escape(table.title)}</h2>'
        f'<p><a href="{table.name}.csv">{table.name}.csv</a></p>'
        f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></section>"
    )


STYLE = (
    "body{font-family:system-ui,sans-serif;margin:1.5rem;color:#222}table{border-collapse:collapse;"
    "font-size:.85rem}td,th{border:1px solid #ccc;padding:.2rem .5rem;text-align:right}"
    "th{background:#f2f2f2}td:first-child{text-align:left}img{max-width:100%}"
)


def write_report(
    sessions: Sequence[SessionRecord], out: str | Path, seed: int = 0, shadow=None
) -> list[Path]:
    """index.html + one CSV per table + one PNG per plot in `out`; returns the files written. `shadow`: a
    `policy.shadow.ShadowReport` of the same sessions (`report --model`), added as a table and a plot."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    tables = report_tables(sessions, seed)
    plots = {name: (lambda n=name: plot_png(n, sessions)) for name in PLOTS}
    if shadow is not None:
        from server.report.shadow_timing import shadow_png, shadow_table

        tables.insert(tables.index(next(t for t in tables if t.name == "timing")) + 1, shadow_table(shadow))
        plots["shadow_timing"] = lambda: shadow_png(shadow)
    for table in tables:
        path = out / f"{table.name}.csv"
        path.write_text(table_csv(table), encoding="utf-8")
        written.append(path)
    for name, draw in plots.items():
        path = out / f"{name}.png"
        path.write_bytes(draw())
        written.append(path)
    ids = ", ".join(str(s.id) for s in sessions)
    page = (
        f'<!doctype html><html lang="en"><head><meta charset="utf-8"><title>Study report</title>'
        f"<style>{STYLE}</style></head><body><h1>Study report: sessions {html.escape(ids)}</h1>"
        + "".join(f'<figure><img src="{n}.png" alt="{n}"></figure>' for n in plots)
        + "".join(_html_table(t) for t in tables)
        + "</body></html>"
    )
    index = out / "index.html"
    index.write_text(page, encoding="utf-8")
    return [index, *written]
