"""Learning curves of the trained baselines: training loss, and success at checkpoints.

The loss comes from each run's ``train.log`` (``vla_agent.train_log.read_losses``); success
from ``hanoi-bench run`` results of checkpoints exported with ``vla-agent export RUN --step
N``, run with ``--label LABEL-step-N`` (any setting, any seed set) into ``--results DIR``.
Writes a two-panel plot (success with its Wilson 95 % interval, one line per setting and seed
set) and prints a markdown table of success per checkpoint.

    vla-agent export outputs/baselines/act-e2e --step 5000 --out outputs/curve/act-e2e-5000
    hanoi-bench run --agent vla-e2e --agent-opt policy=outputs/curve/act-e2e-5000 --label act-e2e-step-5000 \\
        --setting move --seed-set test --episodes 10 --camera-size 128 --out outputs/curve/results
    python bench/baseline_curve.py --run act-e2e=outputs/baselines/act-e2e --run act-pg=outputs/baselines/act-pg \\
        --results outputs/curve/results --plot docs/RESULTS_files/baselines_curve.png
"""

from __future__ import annotations

import argparse
import re
from collections import defaultdict
from pathlib import Path

from hanoi_env.benchmark.report.stats import wilson
from hanoi_env.benchmark.results import find_result_paths, read_results, run_label_of
from vla_agent.train_log import read_losses

_STEP_LABEL = re.compile(r"^(?P<run>.+)-step-(?P<step>\d+)$")


def _run(text: str) -> tuple[str, Path]:
    label, sep, path = text.partition("=")
    if not sep or not label or not path:
        raise argparse.ArgumentTypeError(f"--run takes LABEL=DIR, got {text!r}")
    return label, Path(path)


def checkpoint_success(results: Path) -> dict[str, dict[str, dict[int, tuple[int, int]]]]:
    """run label -> "setting (seed set)" -> step -> (successes, episodes), from results labelled
    LABEL-step-N."""
    table: dict[str, dict[str, dict[int, tuple[int, int]]]] = defaultdict(lambda: defaultdict(dict))
    paths, _ = find_result_paths([results])
    for path in paths:
        parsed = read_results(path)
        match = _STEP_LABEL.match(run_label_of(parsed.header) or "")
        if match is None:
            continue
        rows = parsed.episodes
        setting = f"{parsed.header['setting']['name']} ({parsed.header.get('seed_set', 'dev')} seeds)"
        step = int(match["step"])
        done, total = table[match["run"]][setting].get(step, (0, 0))
        table[match["run"]][setting][step] = (done + sum(bool(r["success"]) for r in rows), total + len(rows))
    return table


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--run", type=_run, action="append", required=True, help="LABEL=DIR of a `vla-agent finetune` output"
    )
    p.add_argument("--results", type=Path, default=None, help="results of exported checkpoints (--label LABEL-step-N)")
    p.add_argument("--plot", type=Path, required=True, help="the PNG to write")
    args = p.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    success = checkpoint_success(args.results) if args.results else {}
    fig, (ax_loss, ax_success) = plt.subplots(1, 2, figsize=(11, 4))
    for label, out in args.run:
        losses = read_losses(out / "train.log")
        if losses:
            steps, values = zip(*losses, strict=True)
            ax_loss.plot(steps, values, label=label)
        for setting, by_step in sorted(success.get(label, {}).items()):
            steps = sorted(by_step)
            rates = [100.0 * by_step[s][0] / by_step[s][1] for s in steps]
            bounds = [wilson(*by_step[s]) for s in steps]
            errors = [[r - 100.0 * lo for r, (lo, _) in zip(rates, bounds, strict=True)],
                      [100.0 * hi - r for r, (_, hi) in zip(rates, bounds, strict=True)]]
            counts = sorted({by_step[s][1] for s in steps})
            ax_success.errorbar(steps, rates, yerr=errors, marker="o", capsize=3,
                                label=f"{label}, {setting}, {'/'.join(map(str, counts))} episodes")
    ax_loss.set(xlabel="training step", ylabel="training loss (LeRobot's, per log window)", yscale="log",
                title="loss")
    ax_success.set(xlabel="training step (checkpoint)", ylabel="success (%)", ylim=(-5, 105),
                   title="success at checkpoints (Wilson 95 % interval)")
    for ax in (ax_loss, ax_success):
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.tight_layout()
    args.plot.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.plot, dpi=120)
    print(f"wrote {args.plot}")
    print("| run | setting | step | success | 95 % interval | episodes |\n|---|---|---|---|---|---|")
    for label, settings in sorted(success.items()):
        for setting, by_step in sorted(settings.items()):
            for step in sorted(by_step):
                done, total = by_step[step]
                lo, hi = wilson(done, total)
                print(f"| {label} | {setting} | {step} | {done} ({100.0 * done / total:.0f} %) "
                      f"| {100 * lo:.0f}-{100 * hi:.0f} % | {total} |")


if __name__ == "__main__":
    main()
