"""``hanoi-bench report``: every table, the plots and ``report.md`` under one folder."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from hanoi_env.benchmark.report.load import load_groups
from hanoi_env.benchmark.report.robustness import robustness_markdown
from hanoi_env.benchmark.report.summary import write_summary
from hanoi_env.benchmark.report.supervision import supervision_markdown
from hanoi_env.benchmark.report.table2 import table2, terminations_markdown
from hanoi_env.benchmark.report.tables import to_latex, to_markdown, write_csv
from hanoi_env.benchmark.report.training import training_table


@dataclass
class ReportOutput:
    files: list[Path]
    table2_markdown: str
    plots_note: str | None = None
    sections: list[str] = field(default_factory=list)  # Markdown sections of report.md, plots excluded
    images: list[Path] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)  # *.jsonl files in the folders given that are not results


def write_report(results: Sequence[Path | str], out: Path | str, *, training: Sequence[tuple[str, Path]] = (),
                 paper: bool = False, plots: bool = True, title: str = "hanoi-bench report",
                 plans: Sequence[Path | str] = (), parse: str = "strict") -> ReportOutput:
    """Write every table (md, tex, csv), the plots and ``report.md`` under ``out``."""
    from hanoi_env.benchmark.plans.grading import load_plans

    out = Path(out)
    plan_records = load_plans(plans) if plans else []  # a malformed plans file fails before anything is written
    out.mkdir(parents=True, exist_ok=True)
    skipped: list[str] = []
    groups = load_groups(results, skipped)
    files: list[Path] = []

    def put(name: str, text: str) -> None:
        (out / name).write_text(text)
        files.append(out / name)

    t2, t2_records = table2(groups, paper)
    t2_md = to_markdown(t2)
    put("table2.md", t2_md)
    put("table2.tex", to_latex(t2, "tab:hanoi_bench_results"))
    put("table2.csv", write_csv(t2_records))
    term_md, term_records = terminations_markdown(groups)
    put("terminations.md", term_md)
    put("terminations.csv", write_csv(term_records))
    files.append(write_summary(groups, out / "summary.json"))
    sections = [t2_md, term_md]
    rob_md, rob_records = robustness_markdown(groups)
    if rob_md:
        put("robustness.md", rob_md)
        put("robustness.csv", write_csv(rob_records))
        sections.append(rob_md)
    sup_md, sup_records = supervision_markdown(groups)
    if sup_md:
        put("supervision.md", sup_md)
        put("supervision.csv", write_csv(sup_records))
        sections.append(sup_md)
    if training:
        t1, t1_records = training_table(training, paper)
        t1_md = to_markdown(t1)
        put("training.md", t1_md)
        put("training.tex", to_latex(t1, "tab:hanoi_bench_training"))
        put("training.csv", write_csv(t1_records))
        sections.append(t1_md)
    if plan_records:
        from hanoi_env.benchmark.plans.grading import plan_tables, write_plan_tables

        verdicts, t3, t4 = plan_tables(plan_records, parse, paper)
        files += write_plan_tables(out, verdicts, t3, t4)
        sections += [to_markdown(t3[0])] + ([to_markdown(t4[0])] if t4 is not None else [])
        sections.append("Plans files: " + ", ".join(f"`{p}`" for p in plans) + f" (read {parse})\n")
    plots_note, images = None, []
    if plots:
        from hanoi_env.benchmark.report.plots import write_plots

        images, plots_note = write_plots(groups, out)
        files += images
    sources = sorted({str(f.path) for g in groups for f in g.files})
    sections.append("Results files: " + ", ".join(f"`{s}`" for s in sources) + "\n")
    if skipped:
        sections.append("Skipped (not results files): " + "; ".join(f"`{s.split(': ', 1)[0]}`" for s in skipped)
                        + "\n")
    page = [f"# {title}", "", *sections]
    if images:
        page.append("**Plots**\n\n" + "\n\n".join(f"![{p.stem}]({p.name})" for p in images) + "\n")
    if plots_note:
        page.append(f"Plots: {plots_note}\n")
    put("report.md", "\n".join(page))
    return ReportOutput(files, t2_md, plots_note, sections, images, skipped)
