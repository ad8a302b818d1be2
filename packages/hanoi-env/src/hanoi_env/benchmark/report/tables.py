"""A small table model and its Markdown, LaTeX and CSV renderings.

A :class:`Table` has a title, value columns (one per agent or planner), and groups of
rows (a setting and its metrics), as in the paper's tables. LaTeX uses ``booktabs`` and
``multirow``; CSV files are long-format records (one value per line, with its interval)
written by :func:`write_csv`.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["Table", "to_latex", "to_markdown", "write_csv"]


@dataclass
class Table:
    title: str
    columns: list[str]
    groups: list[tuple[str, list[tuple[str, list[str]]]]]  # (group label, [(metric, cells)])
    notes: list[str] = field(default_factory=list)
    group_header: str | None = "Setting"  # None: a single group, no group column
    metric_header: str = "Metric"


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def to_markdown(table: Table) -> str:
    grouped = table.group_header is not None
    header = [*([table.group_header] if grouped else []), table.metric_header, *table.columns]
    lines = [f"**{table.title}**", "", "| " + " | ".join(map(_md_cell, header)) + " |",
             "|" + "|".join([*(["---"] if grouped else []), "---", *["---:"] * len(table.columns)]) + "|"]
    for group, rows in table.groups:
        for i, (metric, cells) in enumerate(rows):
            first = [group if i == 0 else ""] if grouped else []
            lines.append("| " + " | ".join(_md_cell(c) for c in [*first, metric, *cells]) + " |")
    if table.notes:
        lines.append("")
        lines.extend(f"- {n}" for n in table.notes)
    return "\n".join(lines) + "\n"


_LATEX_ESCAPES = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                  "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}


def latex_escape(text: str) -> str:
    return "".join(_LATEX_ESCAPES.get(c, c) for c in text)


def to_latex(table: Table, label: str) -> str:
    grouped = table.group_header is not None
    cols = ("l l " if grouped else "l ") + " ".join("r" for _ in table.columns)
    heads = [*([table.group_header] if grouped else []), table.metric_header, *table.columns]
    out = [r"\begin{table}[t]", r"\centering", rf"\caption{{{latex_escape(table.title)}}}",
           r"\begin{footnotesize}", rf"\begin{{tabular}}{{{cols}}}", r"\toprule",
           " & ".join(rf"\textbf{{{latex_escape(h)}}}" if h else "" for h in heads) + r" \\", r"\midrule"]
    for gi, (group, rows) in enumerate(table.groups):
        for i, (metric, cells) in enumerate(rows):
            first = rf"\multirow{{{len(rows)}}}{{*}}{{{latex_escape(group)}}}" if i == 0 and group else ""
            out.append(" & ".join([*([first] if grouped else []), latex_escape(metric), *map(latex_escape, cells)])
                       + r" \\")
        if gi < len(table.groups) - 1:
            out.append(r"\midrule")
    out += [r"\bottomrule", r"\end{tabular}", r"\end{footnotesize}", rf"\label{{{label}}}", r"\end{table}"]
    if table.notes:
        out.append("% " + "\n% ".join(latex_escape(n) for n in table.notes))
    return "\n".join(out) + "\n"


def write_csv(records: Sequence[Mapping[str, Any]], path: Path | str | None = None) -> str:
    """Records as CSV (columns: the union of keys, first-seen order); written to ``path`` if given."""
    fields: list[str] = []
    for r in records:
        for k in r:
            if k not in fields:
                fields.append(k)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    for r in records:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in fields})
    text = buf.getvalue()
    if path is not None:
        Path(path).write_text(text)
    return text
