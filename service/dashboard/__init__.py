"""The HTML dashboard of runs: tables, comparison, trends, distributions, per-image pages."""

from .build import Dashboard, build_dashboard, compare_tables, report_tables, resolve_runs

__all__ = ["Dashboard", "build_dashboard", "compare_tables", "report_tables", "resolve_runs"]
