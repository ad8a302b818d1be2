"""Fixtures for vla-agent: a small LeRobot dataset made with LeRobot's own API, and a tiny
SmolVLA fine-tuned on it with LoRA by ``vla-agent finetune`` (so these tests need no
hanoi-env; tests/integration/test_vla_pipeline.py uses a real `hanoi-env collect` dataset).

The dataset has this project's feature names and shapes (64x64 images to stay light), two
episodes of 24 frames, sub-task commands as tasks, and a gripper that closes (+1) in each
episode's second half while the finger joints close: real LeRobot files, synthetic content.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

FRAMES = 24
TASKS = ("Pick the blue block.", "Place the blue block on the red block.")


def make_dataset(root: Path, episodes: int = 2, size: int = 64, seed: int = 0) -> Path:
    """A LeRobot v3.0 dataset with the env's features (module docstring)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    img = {"dtype": "image", "shape": (size, size, 3), "names": ["height", "width", "channels"]}
    features = {
        "observation.images.image": img,
        "observation.images.wrist_image": img,
        "observation.state": {"dtype": "float32", "shape": (8,), "names": None},
        "action": {"dtype": "float32", "shape": (7,), "names": None},
    }
    ds = LeRobotDataset.create("local/vla-test", fps=20, features=features, root=root, use_videos=False)
    rng = np.random.default_rng(seed)
    for _ in range(episodes):
        for t in range(FRAMES):
            closing = t >= FRAMES // 2
            finger = 0.01 if closing else 0.04
            state = np.r_[rng.normal(0, 0.1, 6), finger, -finger].astype(np.float32)
            action = np.r_[rng.uniform(-0.5, 0.5, 6), 1.0 if closing else -1.0].astype(np.float32)
            ds.add_frame({
                "observation.images.image": rng.integers(0, 255, (size, size, 3), dtype=np.uint8),
                "observation.images.wrist_image": rng.integers(0, 255, (size, size, 3), dtype=np.uint8),
                "observation.state": state, "action": action, "task": TASKS[int(closing)],
            })
        ds.save_episode()
    ds.finalize()
    return root


TINY_POLICY_OPTS = ("num_vlm_layers=2", "resize_imgs_with_padding=[64,64]", "num_steps=2")


def finetune_tiny(dataset: Path, out: Path, mode: str, steps: int = 3,
                  extra: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    """``vla-agent finetune`` of a tiny SmolVLA (LoRA r=4, chunks of 10) on ``dataset``."""
    backbone = out.parent / "tiny-vlm"
    if not backbone.exists():
        subprocess.run([sys.executable, "-m", "vla_agent.cli", "backbone", str(backbone)], check=True,
                       capture_output=True)
    cmd = [sys.executable, "-m", "vla_agent.cli", "finetune", "--dataset", str(dataset), "--policy", "smolvla",
           "--mode", mode, "--out", str(out), "--vlm", str(backbone), "--lora-r", "4", "--steps", str(steps),
           "--batch-size", "2", "--save-freq", str(steps), "--log-freq", "1", "--action-horizon", "10",
           "--no-energy", *(a for o in TINY_POLICY_OPTS for a in ("--policy-opt", o)), *extra]
    return subprocess.run(cmd, capture_output=True, text=True)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    pytest.importorskip("lerobot")
    return make_dataset(tmp_path_factory.mktemp("vla") / "dataset")


@pytest.fixture(scope="session")
def tiny_policy(tiny_dataset, tmp_path_factory) -> Path:
    """OUT/policy of a pg-mode LoRA fine-tuning of a tiny SmolVLA (3 steps)."""
    pytest.importorskip("peft")
    out = tmp_path_factory.mktemp("ft") / "pg"
    proc = finetune_tiny(tiny_dataset, out, "pg", extra=("--image-convention", "upright", "--command-style", "paper"))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out / "policy"


@pytest.fixture(scope="session")
def run_finetune():
    """:func:`finetune_tiny`, for tests that fine-tune into a folder of their own."""
    return finetune_tiny
