"""``activegrasp report``: write report.md and report.html for an experiment folder."""

from __future__ import annotations

from activegrasp.cli import _args

HELP = "write report.md and report.html (figures beside them) for an experiment folder"


def add_arguments(p) -> None:
    p.add_argument("folder", help="an experiment folder (activegrasp experiment --out)")
    _args.common(p, with_seed=False)


def run(args) -> dict:
    from activegrasp.experiment.report import write_report

    return write_report(args.folder)


def human(r: dict) -> str:
    return f"report: {r['report_html']} and {r['report_md']} ({len(r['figures'])} figures)"
