"""Loss per training step from a finetune's train.log, across resumed sessions."""

from vla_agent.train_log import read_losses

CMD = "+ /venv/bin/python -m vla_agent.lerobot_train --dataset.root=/x --steps={steps} --batch_size=8\n"


def _bar(done: int, total: int) -> str:
    return f"Training:  {100 * done // total}%|##| {done}/{total} [00:01<00:46,  1.60s/step]"


def _loss(label: str, loss: float) -> str:
    return (f"INFO 2026-12-24 11:28:37 ot_train.py:435 step:{label} smpl:40 ep:0 epch:0.00 loss:{loss} "
            "grdn:5.1 lr:1e-04\n")


def test_steps_come_from_the_progress_bar_across_a_resume(tmp_path):
    log = tmp_path / "train.log"
    text = CMD.format(steps=3000)
    # first session: logs every 1000 steps, killed after step 2000 (its last checkpoint: 1000)
    text += _bar(999, 3000) + _bar(1000, 3000) + _loss("1K", 0.9)
    text += _bar(2000, 3000) + _loss("2K", 0.5)
    # resumed from step 1000: the bar counts 0..2000 again, steps 2000 and 3000 are logged
    text += ("+ /venv/bin/python -m vla_agent.lerobot_train --config_path=/x/train_config.json "
             "--resume=true --steps=3000\n")
    text += _bar(1000, 2000) + _loss("2K", 0.45)
    text += _bar(2000, 2000) + _loss("3K", 0.2)
    log.write_text(text)
    assert read_losses(log) == [(1000, 0.9), (2000, 0.45), (3000, 0.2)]


def test_a_real_runs_log_gives_every_logged_step(tmp_path):
    log = tmp_path / "train.log"
    text = CMD.format(steps=30) + "".join(_bar(s, 30) + _loss(str(s), 10.0 / s) for s in range(5, 31, 5))
    log.write_text(text)
    assert [s for s, _ in read_losses(log)] == [5, 10, 15, 20, 25, 30]


def _checkpoint(folder, step, complete=True):
    """A LeRobot checkpoint's files (contents do not matter here); incomplete: killed mid-save."""
    import json

    d = folder / f"{step:06d}"
    (d / "pretrained_model").mkdir(parents=True)
    (d / "pretrained_model" / "config.json").write_text("{}")
    (d / "pretrained_model" / "train_config.json").write_text(json.dumps({"scheduler": {"type": "cosine"}}))
    (d / "training_state").mkdir()
    for name in ("training_step.json", "optimizer_state.safetensors"):
        (d / "training_state" / name).write_text("x")
    if complete:
        (d / "training_state" / "scheduler_state.json").write_text("{}")
    return d


def test_a_kill_during_a_save_leaves_last_on_the_latest_complete_checkpoint(tmp_path):
    import pytest

    from vla_agent.finetune import _repair_last, checkpoint_steps

    folder = tmp_path / "run" / "train" / "checkpoints"
    _checkpoint(folder, 5)
    _checkpoint(folder, 10)
    _checkpoint(folder, 15, complete=False)  # the save the kill interrupted; `last` unlinked meanwhile
    assert checkpoint_steps(tmp_path / "run") == [5, 10]
    with pytest.warns(UserWarning, match="now names 000010, the latest complete checkpoint"):
        _repair_last(tmp_path / "run" / "train")
    assert (folder / "last").resolve() == (folder / "000010").resolve()
    (folder / "last").unlink()
    (folder / "last").symlink_to("000015")  # pointing at an incomplete one: repaired too
    with pytest.warns(UserWarning):
        _repair_last(tmp_path / "run" / "train")
    assert (folder / "last").resolve().name == "000010"


def test_only_an_incomplete_first_checkpoint_is_a_failed_start(tmp_path):
    import json

    from vla_agent.finetune import MANIFEST, _failed_start, _repair_last

    out = tmp_path / "run"
    folder = out / "train" / "checkpoints"
    _checkpoint(folder, 5, complete=False)
    (out / MANIFEST).write_text(json.dumps({"format": 1}))
    (out / "training_energy.json").write_text("{}")
    _repair_last(out / "train")
    assert _failed_start(out)  # nothing to resume from


def test_resuming_a_finished_training_does_nothing_and_measures_nothing(tmp_path):
    """A rerun of a finished recipe (``make train-baselines`` after its last step) neither
    starts lerobot-train nor writes an empty energy session; a larger ``--steps`` would."""
    import subprocess
    import sys

    from vla_agent.finetune import finished_training

    out = tmp_path / "run"
    folder = out / "train" / "checkpoints"
    _checkpoint(folder, 10)
    (folder / "last").symlink_to("000010")
    assert finished_training(out, 10) is None  # no policy assembled yet: the resume assembles it
    (out / "policy").mkdir()
    (out / "policy" / "config.json").write_text("{}")
    assert finished_training(out, 10) == 10 and finished_training(out, 8) == 10
    assert finished_training(out, 20) is None
    cmd = [sys.executable, "-m", "vla_agent.cli", "finetune", "--dataset", str(tmp_path / "absent"), "--policy",
           "act", "--mode", "e2e", "--full", "--out", str(out), "--steps", "10", "--resume"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "is trained to step 10 (--steps 10); nothing to resume" in proc.stderr
    assert not list(out.glob("training_energy*"))
