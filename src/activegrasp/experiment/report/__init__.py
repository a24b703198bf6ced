"""The experiment's report (``activegrasp report DIR``): ``report.md`` and ``report.html`` with PNG
figures beside them (``figures/``), offline (nothing is fetched), the paper's numbers next to ours."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from activegrasp.errors import InputError
from activegrasp.experiment.config import EXPERIMENT_FORMAT_VERSION
from activegrasp.experiment.report.answers import answers_markdown
from activegrasp.experiment.report.base import _LOADED, METHOD_COLOURS, _load, _Report
from activegrasp.experiment.report.hold_tests import hold_tests_section
from activegrasp.experiment.report.results import (
    PAPER_HEADLINE,
    _label_section,
    _paper_headline,
    _pooled_section,
    _statistics_intro,
    _success_section,
    _summary_box,
)
from activegrasp.experiment.report.robot import reachability_section
from activegrasp.experiment.report.runs import (
    _bandit_section,
    _pictures_section,
    _stages_section,
    _training_section,
    arm_table,
)
from activegrasp.experiment.report.studies import (
    _ablation_section,
    _entropy_section,
    _sweep_section,
    _variance_section,
)
from activegrasp.outputs import atomic_path, check_output, is_png, write_text_atomic


def _is_report_md(p: Path) -> bool:
    try:
        with open(p, "rb") as f:
            return f.read(64).startswith(b"# activegrasp experiment")
    except OSError:
        return False


def _is_report_json(p: Path) -> bool:
    try:
        d = json.loads(p.read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return False
    return isinstance(d, dict) and {"experiment", "success", "differences"} <= set(d)


def _is_report_html(p: Path) -> bool:
    try:
        with open(p, "rb") as f:
            return b"<title>activegrasp report</title>" in f.read(400)
    except OSError:
        return False


def check_report_outputs(out: Path) -> None:
    """The report's files in ``out`` are absent or were written by this command."""
    check_output(out / "report.md", "report", "a report", _is_report_md)
    check_output(out / "report.html", "report", "a report", _is_report_html)
    check_output(out / "report.json", "report", "a report", _is_report_json)
    for f in (out / "figures").glob("*.png") if (out / "figures").is_dir() else []:
        check_output(f, "report", "a figure", is_png)


def write_report(out: str | Path) -> dict:
    """Write ``report.md`` and ``report.html`` (and ``figures/*.png``) for the experiment in ``out``.
    A folder whose files are damaged or were not written by ``activegrasp experiment`` is refused in
    one line naming the file; a report or figure there that this command did not write is never replaced."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out} is a file, not an experiment folder")
    if not (out / "experiment.json").is_file():
        raise InputError(f"{out} is not an experiment folder (no experiment.json)")
    meta = _load(out / "experiment.json")
    if meta.get("format_version") != EXPERIMENT_FORMAT_VERSION:
        raise InputError(f"{out} holds an experiment of format {meta.get('format_version')!r}; this report reads "
                         f"{EXPERIMENT_FORMAT_VERSION} (rerun activegrasp experiment into a new folder)")
    check_report_outputs(out)
    _LOADED.clear()
    try:
        return _write_report(out)
    except (KeyError, TypeError, IndexError, AttributeError, ValueError) as exc:  # valid JSON, not what we wrote
        where = _LOADED[-1] if _LOADED else out
        raise InputError(f"{where} does not hold what activegrasp experiment writes ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else ''}); rerun activegrasp experiment on {out}") from None


def _write_report(out: Path) -> dict:
    rep = _Report(out)
    figs = rep.layout.figures
    if figs.exists() and not figs.is_dir():
        raise InputError(f"{figs} is a file; the report writes its figures in that folder")
    evals = rep.evals()
    _statistics_intro(rep)
    head = len(rep.md)
    for set_name, by_method in evals.items():
        _success_section(rep, set_name, by_method)
    _pooled_section(rep, evals)
    reachability_section(rep, evals)
    hold_tests_section(rep, evals)
    _label_section(rep, evals)
    _variance_section(rep, evals)
    _sweep_section(rep, evals)
    _entropy_section(rep)
    _ablation_section(rep, evals)
    _bandit_section(rep)
    _pictures_section(rep)
    _training_section(rep)
    _stages_section(rep)
    rep.md[head:head] = _summary_box(rep) + _paper_headline(rep)
    rep.md[2:2] = answers_markdown(rep.data)  # the report opens with them, under its title
    figs.mkdir(exist_ok=True)
    for name, data in rep.pngs.items():
        with atomic_path(figs / name) as tmp:
            tmp.write_bytes(data)
    write_text_atomic(rep.layout.report_md, "\n".join(rep.md))
    write_text_atomic(rep.layout.report_json, json.dumps(_finite(rep.data), indent=1, sort_keys=True, default=str))
    write_text_atomic(rep.layout.report_html, _html("\n".join(rep.md)))
    return {"report_md": str(rep.layout.report_md), "report_html": str(rep.layout.report_html), "report_json": str(rep.layout.report_json),
            "figures": [n for n, _ in rep.images]}


def _finite(x):
    """JSON without NaN (an interval not judged is null)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, np.generic):
        return _finite(x.item())
    return x


def _html(md: str) -> str:
    """The report's markdown as an offline HTML page, rendered by markdown-it-py (CommonMark with tables; raw
    HTML in the text is escaped, not passed through)."""
    from markdown_it import MarkdownIt

    body = MarkdownIt("commonmark", {"html": False}).enable("table").render(md)
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
             "table{border-collapse:collapse;margin:1em 0;font-size:14px}td,th{border:1px solid #bbb;padding:4px 8px}"
             "th{background:#eee}img{max-width:100%}blockquote{border:2px solid #4a7;background:#f3faf5;margin:1em 0;"
             "padding:.2em 1em;border-radius:6px}")
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>activegrasp report</title><style>{style}</style></head>"
            f"<body>{body}</body></html>")


__all__ = ["METHOD_COLOURS", "PAPER_HEADLINE", "arm_table", "check_report_outputs", "write_report"]
