"""The training loss of a ``vla-agent finetune`` run, step by step, from its ``train.log``.

LeRobot 0.4.4 logs the loss averaged over every ``--log-freq`` steps in a line like
``step:12K smpl:96K ... loss:0.312 ...``, the step rounded to thousands, so the log alone
does not say which step a line is. Its progress bar does: the line is printed right after
the bar's ``n/T`` counter, where ``T`` is the session's ``--steps`` minus the step it
started at (a resumed session counts from 0 again). :func:`read_losses` reads each
session's ``--steps`` from the command line ``finetune`` logs before it (``+ ...``) and
turns every loss line into ``(absolute step, loss)``. Steps logged twice (a session killed
after its last checkpoint, then resumed from it) keep the later session's value.
"""

from __future__ import annotations

import re
from pathlib import Path

__all__ = ["read_losses"]

_COMMAND = re.compile(r"^\+ .*?--steps=(\d+)", re.MULTILINE)
_BAR = re.compile(r"(\d+)/(\d+) \[")
_LOSS = re.compile(r"\bstep:\S+ .*?\bloss:([0-9.eE+-]+|nan|inf)")


def read_losses(train_log: str | Path) -> list[tuple[int, float]]:
    """``(step, loss)`` of every loss line of ``train_log`` (module docstring), by step."""
    text = Path(train_log).read_text(errors="replace")
    sessions = list(_COMMAND.finditer(text))
    by_step: dict[int, float] = {}
    for i, command in enumerate(sessions):
        total = int(command.group(1))
        end = sessions[i + 1].start() if i + 1 < len(sessions) else len(text)
        body = text[command.end():end]
        last_bar: re.Match[str] | None = None
        pos = 0
        for loss in _LOSS.finditer(body):
            for bar in _BAR.finditer(body, pos, loss.start()):
                last_bar = bar
            pos = loss.end()
            if last_bar is None:
                continue  # no progress bar before it (disabled): the step is unknown
            done, remaining = int(last_bar.group(1)), int(last_bar.group(2))
            by_step[total - remaining + done] = float(loss.group(1))
    return sorted(by_step.items())
