"""The HTML reports: the compare report (:mod:`.compare`), the bench, stability and temporal pages
(:mod:`.bench`, :mod:`.stability`, :mod:`.temporal`), their plots (:mod:`.plots`, :mod:`.svg`), the
viewer's image and map payloads (:mod:`.layers`), the hub that links every report (:mod:`.hub`),
the machine statement and per-result flags (:mod:`.runinfo`), the terminal summary (:mod:`.summary_text`)
and what the pages share (:mod:`.common`: formats, method colours, the one Jinja environment).
The CSS and JavaScript live in ``assets/`` as real files and are inlined into each page, so every
page stays one self-contained offline file."""

from __future__ import annotations

from harness.report.common import METHOD_COLOURS, METRIC_LABELS, fmt, fmt_ms, label, method_groups, method_order
from harness.report.compare import (
    FLOOR_FACTOR,
    PRIMARY,
    case_files,
    format_summary,
    render_compare_index,
    render_compare_pages,
    summary_rows,
    write_compare_report,
)
from harness.report.hub import render_hub, write_hub
from harness.report.plots import across_cases, colorbar_svg, cone_steps_svg, error_time_svg

__all__ = [
    "write_compare_report",
    "render_compare_index",
    "render_compare_pages",
    "PRIMARY",
    "error_time_svg",
    "summary_rows",
    "format_summary",
    "write_hub",
    "render_hub",
    "across_cases",
    "case_files",
    "method_order",
    "label",
    "METHOD_COLOURS",
    "METRIC_LABELS",
    "fmt",
    "fmt_ms",
    "method_groups",
    "FLOOR_FACTOR",
    "colorbar_svg",
    "cone_steps_svg",
]
