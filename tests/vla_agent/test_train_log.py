"""Loss per training step from a finetune's train.log, across resumed sessions."""

from vla_agent.train_log import read_losses

CMD = "+ /venv/bin/python -m vla_agent.lerobot_train --dataset.root=/x --steps={steps} --batch_size=8\n"


def _bar(done: int, total: int) -> str:
    return f"Training:  {100 * done // total}%|##| {done}/{total} [00:01<00:46,  1.60s/step]"


def _loss(label: str, loss: float) -> str:
    return f"INFO 2026-12-24 11:28:37 ot_train.py:435 step:{label} smpl:40 ep:0 epch:0.00 loss:{loss} grdn:5.1 lr:1e-04\n"


def test_steps_come_from_the_progress_bar_across_a_resume(tmp_path):
    log = tmp_path / "train.log"
    text = CMD.format(steps=3000)
    # first session: logs every 1000 steps, killed after step 2000 (its last checkpoint: 1000)
    text += _bar(999, 3000) + _bar(1000, 3000) + _loss("1K", 0.9)
    text += _bar(2000, 3000) + _loss("2K", 0.5)
    # resumed from step 1000: the bar counts 0..2000 again, steps 2000 and 3000 are logged
    text += "+ /venv/bin/python -m vla_agent.lerobot_train --config_path=/x/train_config.json --resume=true --steps=3000\n"
    text += _bar(1000, 2000) + _loss("2K", 0.45)
    text += _bar(2000, 2000) + _loss("3K", 0.2)
    log.write_text(text)
    assert read_losses(log) == [(1000, 0.9), (2000, 0.45), (3000, 0.2)]


def test_a_real_runs_log_gives_every_logged_step(tmp_path):
    log = tmp_path / "train.log"
    text = CMD.format(steps=30) + "".join(_bar(s, 30) + _loss(str(s), 10.0 / s) for s in range(5, 31, 5))
    log.write_text(text)
    assert [s for s, _ in read_losses(log)] == [5, 10, 15, 20, 25, 30]
