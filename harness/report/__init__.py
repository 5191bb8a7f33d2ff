"""The HTML reports: the compare report (:mod:`.page`), its plots (:mod:`.plots`), the viewer's
image and map payloads (:mod:`.layers`), the hub that links every report (:mod:`.hub`) and what
the pages share (:mod:`.common`). The CSS and JavaScript live in ``assets/`` as real files and are
inlined into each page, so every page stays one self-contained offline file."""
from __future__ import annotations

from harness.report.common import METHOD_COLOURS, METRIC_LABELS, fmt, fmt_ms, label, method_groups, method_order
from harness.report.hub import write_hub, render_hub
from harness.report.compare import FLOOR_FACTOR, PRIMARY, _ranks, case_files, format_summary, render_html, render_pages, summary_rows, write_report
from harness.report.plots import across_cases, colorbar_svg, cone_steps_svg, error_time_svg

RANK_TOLERANCE = 0.005

__all__ = ["write_report", "render_html", "render_pages", "PRIMARY", "error_time_svg", "summary_rows",
           "format_summary", "write_hub", "render_hub", "across_cases", "case_files", "method_order", "label"]
