"""The paper's published figures (RTX 4090), for an optional comparison column.

"The Price Is Not Right" (Duggan, Lorang, Lu, Scheutz), Tables I-III, as quoted in the
suite's FACTS.md. Reports show them only with ``--paper``, labelled "(paper)": they were
measured on other hardware with other agents and are never mixed into our figures.
"""

from __future__ import annotations

__all__ = ["PAPER_AGENTS", "PAPER_PLANNERS", "PAPER_PLANS", "PAPER_PLAN_QUERIES", "PAPER_TABLE2", "PAPER_TRAINING"]

PAPER_AGENTS = ("E2E-VLA", "PG-VLA", "NSM")

# (setting key, metric) -> value per paper agent, in the report's units.
PAPER_TABLE2: dict[tuple[str, str], tuple[float, float, float]] = {
    ("all", "GPU power (W)"): (72.4, 70.8, 0.0),
    ("all", "CPU power (W)"): (42.8, 43.2, 19.4),
    ("all", "Total power (W)"): (115.2, 114.0, 19.4),
    ("move", "Success (%)"): (87.0, 59.6, 99.0),
    ("move", "Duration (s)"): (13.8, 12.4, 6.3),
    ("move", "Episode energy (kJ)"): (1.59, 1.41, 0.12),
    ("hanoi3", "Success (%)"): (34.0, 0.0, 95.0),
    ("hanoi3", "Advancement (%)"): (49.6, 23.9, 97.3),
    ("hanoi3", "Episode energy (kJ)"): (7.96, 6.94, 0.83),
    ("hanoi4", "Success (%)"): (0.0, 0.0, 78.0),
    ("hanoi4", "Advancement (%)"): (2.5, 3.6, 84.4),
    ("hanoi4", "Episode energy (kJ)"): (5.77, 4.96, 1.44),
}

# metric -> value per paper agent (Table I).
PAPER_TRAINING: dict[str, tuple[str, str, str]] = {
    "Time": ("1d 16h 26m", "1d 15h 42m", "34m"),
    "GPU mean util. (%)": ("100", "100", "100"),
    "GPU mean power (W)": ("423.6", "409.1", "316.5"),
    "GPU energy (MJ)": ("61.7", "58.5", "0.65"),
    "CPU mean util. (%)": ("3.12", "3.13", "10.5"),
    "CPU mean power (W)": ("46.6", "44.7", "97.7"),
    "CPU energy (MJ)": ("6.8", "6.4", "0.2"),
    "Total energy (MJ)": ("68.5", "64.9", "0.85"),
}

PAPER_PLANNERS = ("GPT-5", "Qwen2.5-VL-7B", "PaliGemma-3B")
# Queries behind each paper figure: "10 pairs of initial and goal images per Towers of
# Hanoi configuration", "the 50 plans produced for the five tower configurations" (Sec. V);
# Table IV is "averaged across the 50 queries".
PAPER_PLAN_QUERIES = 50
# Table III (percent of 50 plans) and Table IV (mean per query; GPT-5 ran through an API,
# so it has no hardware figures). The paper's "Invalid" counts every plan that is not a
# valid plan, so it compares with our invalid and unparseable together.
PAPER_PLANS: dict[str, tuple[float | None, float | None, float | None]] = {
    "Optimal (%)": (84.0, 0.0, 0.0),
    "Suboptimal (%)": (0.0, 0.0, 0.0),
    "Invalid (%)": (16.0, 100.0, 100.0),
    "Latency (s)": (63.1, 1.83, 0.22),
    "GPU util. (%)": (None, 14.3, 4.65),
    "GPU power (W)": (None, 105.8, 92.9),
    "GPU energy (J)": (None, 193.6, 20.4),
    "CPU util. (%)": (None, 5.00, 5.48),
    "CPU power (W)": (None, 41.3, 38.0),
    "CPU energy (J)": (None, 75.6, 8.4),
    "Total energy (J)": (None, 269.2, 28.8),
}
