"""A fine-tuning under energy-meter stopped by Ctrl-C or SIGTERM: its energy document is kept,
nothing is left running, and ``--resume`` continues from the last checkpoint."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("lerobot")
pytest.importorskip("energy_meter")

from vla_agent.finetune import checkpoint_steps

SMALL_ACT = ("dim_model=32", "n_heads=2", "dim_feedforward=64", "n_encoder_layers=1", "n_decoder_layers=1",
             "n_vae_encoder_layers=1")


def _cmd(dataset: Path, out: Path, steps: int, resume: bool = False) -> list[str]:
    return [sys.executable, "-m", "vla_agent.cli", "finetune", "--dataset", str(dataset), "--policy", "act",
            "--mode", "e2e", "--full", "--out", str(out), "--steps", str(steps), "--batch-size", "2",
            "--save-freq", "5", "--log-freq", "1", "--action-horizon", "8", "--warmup-steps", "1",
            "--image-convention", "upright", "--command-style", "paper",
            *(a for o in SMALL_ACT for a in ("--policy-opt", o)), *(["--resume"] if resume else [])]


def _start(cmd: list[str]) -> subprocess.Popen:
    # a session of its own: its process group is what a terminal's Ctrl-C signals
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env={**os.environ, "OMP_NUM_THREADS": "1"})


def _wait_for_checkpoint(out: Path, proc: subprocess.Popen, timeout: float = 300.0) -> None:
    deadline = time.monotonic() + timeout
    while not checkpoint_steps(out):
        assert proc.poll() is None, proc.stderr.read()[-3000:]
        assert time.monotonic() < deadline, "no checkpoint in time"
        time.sleep(0.5)


def _left_running(out: Path) -> list[str]:
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if str(out) in cmdline:
            found.append(f"{pid}: {cmdline[:120]}")
    return found


@pytest.mark.slow
def test_ctrl_c_and_sigterm_keep_the_energy_and_leave_nothing_running(tiny_dataset, tmp_path):
    out = tmp_path / "run"
    proc = _start(_cmd(tiny_dataset, out, 100_000))
    _wait_for_checkpoint(out, proc)
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C in a terminal
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 130, err[-3000:]
    assert "interrupted" in err and "--resume" in err
    assert not _left_running(out)
    first = json.loads((out / "training_energy.json").read_text())
    assert first["status"] == "interrupted" and first["result"]["duration_s"] > 0

    last = max(checkpoint_steps(out))
    resumed = subprocess.run(_cmd(tiny_dataset, out, last + 2, resume=True), capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert max(checkpoint_steps(out)) == last + 2 and (out / "policy" / "config.json").is_file()
    assert json.loads((out / "training_energy.session2.json").read_text())["status"] == "completed"

    proc = _start(_cmd(tiny_dataset, out, 100_000, resume=True))
    deadline = time.monotonic() + 300
    while max(checkpoint_steps(out)) <= last + 2:
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)  # `kill PID` of the command alone (a job scheduler's stop)
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 128 + signal.SIGTERM, err[-3000:]  # stopped, as a shell reports it: not "failed"
    assert "stopped by SIGTERM" in err and "--resume" in err
    assert not _left_running(out)  # lerobot-train did not outlive the command
    third = json.loads((out / "training_energy.session3.json").read_text())
    assert third["status"] == "killed by SIGTERM" and third["result"]["duration_s"] > 0


def test_a_start_stopped_before_its_first_checkpoint_starts_again_keeping_its_energy(tiny_dataset, tmp_path):
    """What a start stopped before its first checkpoint leaves (its manifest, log and energy
    document) does not block the next start, which keeps the log and the energy beside its own."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "finetune.json").write_text(json.dumps({"format": 1, "config": {}, "sessions": 1}))
    (out / "train.log").write_text("+ lerobot-train ...\nKeyboardInterrupt\n")
    (out / "training_energy.json").write_text(json.dumps({"status": "interrupted"}))
    proc = subprocess.run([*_cmd(tiny_dataset, out, 2), "--no-energy"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "stopped before its first checkpoint; starting it again" in proc.stderr
    assert (out / "policy" / "config.json").is_file() and (out / "train.failed.log").is_file()
    assert json.loads((out / "training_energy.json").read_text()) == {"status": "interrupted"}


@pytest.mark.parametrize("checkpointed", [False, True])
def test_the_stop_message_says_what_a_rerun_does(tmp_path, checkpointed):
    """Stopped before its first checkpoint, there is nothing to continue: the message says the
    rerun starts again, not "continue with --resume"."""
    out = tmp_path / "run"
    if checkpointed:
        ckpt = out / "train" / "checkpoints" / "000005"  # the files checkpoint_steps counts as complete
        for name in ("pretrained_model/config.json", "training_state/training_step.json",
                     "training_state/optimizer_state.safetensors"):
            (ckpt / name).parent.mkdir(parents=True, exist_ok=True)
            (ckpt / name).write_text("{}")
        (ckpt / "pretrained_model" / "train_config.json").write_text('{"scheduler": null}')
    code = f"from pathlib import Path; from vla_agent.cli import _end_stopped; _end_stopped(Path({str(out)!r}), " \
           "'stopped by SIGTERM', 'SIGTERM')"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == -signal.SIGTERM, proc.stderr[-2000:]
    if checkpointed:
        assert "keeps its checkpoints: continue with --resume" in proc.stderr
    else:
        assert "before the first checkpoint" in proc.stderr and "step 0" in proc.stderr
