"""Reports from results files: the paper's Table II, terminations, and Table I (training).

``hanoi-bench report RESULTS... --out DIR`` writes, under DIR:

- ``table2.md``, ``table2.tex``, ``table2.csv``: per setting and agent, success rate,
  task advancement, episode duration, episode energy and mean GPU/CPU/total power, each
  with a 95 % interval (:mod:`hanoi_env.benchmark.report.stats`), plus an "All settings" power
  block as in the paper;
- ``terminations.md``/``.csv``: how episodes ended;
- ``summary.json``: the figures as numbers, per setting and agent (:func:`summary_doc`,
  shaped like ``lerobot-eval``'s ``eval_info.json``; ``docs/formats/summary.md``);
- ``training.md``/``.tex``/``.csv`` (with ``--training``): Table I from energy-meter
  JSON documents (``energy-meter run`` output or a window document);
- ``plans.md``/``.tex``/``.csv``, ``plan_cost.*`` and ``plan_verdicts.jsonl`` (with
  ``--plans``): Tables III and IV of plans files (:mod:`hanoi_env.benchmark.plans.grading`);
- ``report.md``: all of it, with the plots of :mod:`hanoi_env.benchmark.report.plots`.

Files of the same agent and setting are merged (e.g. shards run on several machines)
when their headers agree; an episode index present twice is an error. All files of one
report must share one evaluation protocol (:mod:`hanoi_env.benchmark.protocols`); Table
II names it in its title and notes.

Rows are kept apart by seed set (``dev``, or the reserved ``test`` seeds: a block titled
"(test seeds)", ``task_group`` ``<key>@test`` in ``summary.json``) and by run label
(``--label``: the column "nsm [full]"). A group whose episodes came from different agent
builds (``--resume --allow-mixed``, or shards run from different code) gets a note naming
which episodes came from which code commit, model digest and configuration.
"""

from hanoi_env.benchmark.report.aggregate import GroupStats, group_stats
from hanoi_env.benchmark.report.load import Group, load_groups
from hanoi_env.benchmark.report.summary import summary_doc, write_summary
from hanoi_env.benchmark.report.table2 import table2, terminations_markdown
from hanoi_env.benchmark.report.training import check_training, parse_training_args, training_table
from hanoi_env.benchmark.report.write import ReportOutput, write_report

__all__ = [
    "Group",
    "GroupStats",
    "ReportOutput",
    "check_training",
    "group_stats",
    "load_groups",
    "parse_training_args",
    "summary_doc",
    "table2",
    "terminations_markdown",
    "training_table",
    "write_report",
    "write_summary",
]
