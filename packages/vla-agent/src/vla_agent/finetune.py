"""``vla-agent finetune``: LeRobot's training (``lerobot-train``) on a ``hanoi-env collect`` dataset.

What it does, in order, all under ``OUT``:

1. ``dataset_view/``: a view of the dataset for the mode, not a copy. ``data/``, ``images/``
   and ``videos/`` are symbolic links to the dataset's; only ``meta/tasks.parquet`` is
   rewritten, row for row, so every frame's ``task`` is the constant prompt (``e2e``) or
   its sub-task command in the requested command style (``pg``). LeRobot reads a frame's
   task as ``tasks.iloc[task_index]``, so the frames themselves are untouched.
2. ``base/``: the policy training starts from: ``--base DIR`` (a pretrained LeRobot
   policy; required for pi0/pi05), else one built from configuration with only the env's
   observations as inputs (:func:`build_base`): SmolVLA on ``--vlm`` (a backbone directory
   or Hub id; ``vla-agent backbone`` writes one offline), ACT and Diffusion from scratch.
   LeRobot's PEFT needs it: it refuses to wrap a policy without a pretrained path.
3. ``train/``: ``lerobot-train --policy.path=base`` (through :mod:`vla_agent.lerobot_train`,
   which fixes LeRobot 0.4.4's LoRA resume) (LoRA through ``--peft.*`` for SmolVLA,
   pi0, pi05 unless ``--full``; ACT and Diffusion train fully), checkpoints
   every ``--save-freq`` steps, ``--resume`` continues from ``train/checkpoints/last``.
   LeRobot shows the progress bar and logs the loss; ``train.log`` keeps everything.
4. ``policy/``: the last checkpoint's ``pretrained_model`` with ``vla_conventions.json``
   (the mode, prompt, the dataset's image convention and command style, the gripper
   sign measured on the dataset, the replan interval), ``base/`` and ``vlm/`` copied in:
   a directory the agent and ``vla-agent serve`` load (:mod:`vla_agent.checkpoint`).

Under ``energy-meter run`` when energy-meter is installed (``--no-energy`` to skip), the
command measures itself and writes ``OUT/training_energy.json`` (``.sessionN.json`` for
resumed sessions): the document ``hanoi-bench report --training LABEL=FILE`` reads for
Table I. vla-agent never imports energy-meter: it runs its CLI.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from vla_agent.checkpoint import IMAGE_FEATURES, LANGUAGE_FREE, PI0_FAMILY
from vla_agent.command_input import COMMAND_FEATURE
from vla_agent.conventions import (
    COMMAND_STYLES,
    E2E_PROMPT,
    IMAGE_CONVENTIONS,
    MODES,
    Conventions,
    infer_gripper_convention,
    restyle_command,
)

__all__ = [
    "LORA_POLICIES",
    "PAPER",
    "POLICIES",
    "FinetuneConfig",
    "FinetuneError",
    "checkpoint_steps",
    "dataset_conventions",
    "export_checkpoint",
    "finetune",
    "lerobot_train_args",
    "make_view",
]

POLICIES = ("smolvla", "pi0", "pi05", "act", "diffusion")
LORA_POLICIES = ("smolvla", "pi0", "pi05")
# The paper's pi0 fine-tuning (openpi's pi0 LoRA config): 30k steps, batch 32, cosine decay
# with 1000 warm-up steps from a 2.5e-5 peak to 2.5e-6, action horizon 50, AdamW
# (betas 0.9/0.95, weight decay 1e-10, gradient clip 1.0).
PAPER = {"steps": 30_000, "batch_size": 32, "lr": 2.5e-5, "decay_lr": 2.5e-6, "warmup_steps": 1000,
         "action_horizon": 50, "betas": (0.9, 0.95), "weight_decay": 1e-10, "grad_clip_norm": 1.0}
MANIFEST = "finetune.json"
CHILD_ENV = "VLA_AGENT_FINETUNE_CHILD"


class FinetuneError(RuntimeError):
    """Fine-tuning cannot start or did not finish (the message says which and why)."""


@dataclass(frozen=True)
class FinetuneConfig:
    """Everything ``vla-agent finetune`` takes (defaults: the paper's, see :data:`PAPER`)."""

    dataset: Path
    out: Path
    policy: str = "smolvla"
    mode: str = "e2e"
    lora_r: int | None = 16  # None: full fine-tuning
    steps: int = PAPER["steps"]
    batch_size: int = PAPER["batch_size"]
    lr: float = PAPER["lr"]
    warmup_steps: int = PAPER["warmup_steps"]
    action_horizon: int = PAPER["action_horizon"]
    save_freq: int = 5000
    log_freq: int = 100
    seed: int = 0
    device: str = "cpu"
    num_workers: int = 0
    base: str | None = None
    vlm: str | None = None
    prompt: str = E2E_PROMPT
    command_style: str | None = None  # None: the dataset's
    image_convention: str | None = None  # None: the dataset's (this project's: upright)
    policy_options: dict[str, str] = field(default_factory=dict)
    rename_map: dict[str, str] | None = None  # --base: our camera feature -> the base's (None: inferred)

    def __post_init__(self) -> None:
        if self.policy not in POLICIES:
            raise FinetuneError(f"--policy must be one of {list(POLICIES)}, got {self.policy!r}")
        if self.mode not in MODES:
            raise FinetuneError(f"--mode must be one of {list(MODES)}, got {self.mode!r}")
        if self.lora_r is not None and self.policy not in LORA_POLICIES:
            raise FinetuneError(
                f"--lora-r: LoRA applies to {list(LORA_POLICIES)}; {self.policy} trains fully (pass --full)"
            )
        for name in ("steps", "batch_size", "action_horizon", "save_freq", "log_freq"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise FinetuneError(f"--{name.replace('_', '-')} must be a positive integer, got {value!r}")
        if self.lora_r is not None and self.lora_r < 1:
            raise FinetuneError(f"--lora-r must be a positive integer, got {self.lora_r!r}")
        if self.command_style is not None and self.command_style not in COMMAND_STYLES:
            raise FinetuneError(f"--command-style must be one of {list(COMMAND_STYLES)}, got {self.command_style!r}")
        if self.rename_map is not None and self.base is None:
            raise FinetuneError("--rename-map maps our cameras onto a pretrained --base's; there is no --base")
        if self.image_convention is not None and self.image_convention not in IMAGE_CONVENTIONS:
            raise FinetuneError(
                f"--image-convention must be one of {list(IMAGE_CONVENTIONS)}, got {self.image_convention!r}"
            )


# -- the dataset -------------------------------------------------------------------------------


def _frame_size(info: dict[str, Any]) -> int:
    """The side of the dataset's (square) camera frames."""
    shape = info["features"].get("observation.images.image", {}).get("shape") or [224]
    return int(shape[0])


def _read_info(dataset: Path) -> dict[str, Any]:
    info_path = dataset / "meta" / "info.json"
    if not info_path.is_file():
        raise FinetuneError(
            f"{dataset} is not a LeRobot dataset ({info_path} is missing); make one with `hanoi-env collect`"
        )
    info = json.loads(info_path.read_text())
    feats = info.get("features", {})
    want = {"observation.state": [8], "action": [7]}
    for key, shape in want.items():
        if key not in feats or list(feats[key]["shape"]) != shape:
            got = feats.get(key, {}).get("shape")
            raise FinetuneError(f"{dataset}: feature {key!r} must have shape {shape} (the env's), got {got}")
    return info


def dataset_conventions(dataset: Path, image_convention: str | None, command_style: str | None) -> tuple[str, str]:
    """The image convention and command style of a dataset's frames and tasks.

    A ``hanoi-env collect`` dataset (``hanoi_collection.json``) holds upright images and the
    env's ("paper") commands. Any other dataset must say: pass both options (the paper's
    released dataset: ``openpi`` images, ``released`` commands).
    """
    ours = (dataset / "hanoi_collection.json").is_file()
    if ours:
        if image_convention not in (None, "upright"):
            raise FinetuneError(
                f"{dataset} is a hanoi-env collection: its images are upright; a checkpoint trained on it is "
                f"'upright' (--image-convention {image_convention!r} would mislabel it)"
            )
        return "upright", "paper"
    if image_convention is None or command_style is None:
        raise FinetuneError(
            f"{dataset} is not a hanoi-env collection, so its image convention and command style are unknown: "
            f"pass --image-convention {{{','.join(IMAGE_CONVENTIONS)}}}"
            f" and --command-style {{{','.join(COMMAND_STYLES)}}}"
        )
    return image_convention, command_style


def make_view(dataset: Path, view: Path, tasks: Callable[[str], str], command_vectors: bool = False) -> Path:
    """A view of ``dataset`` whose task strings are ``tasks(original)`` (module docstring, step 1).

    ``command_vectors``: the view's frames also hold their command as a vector,
    ``observation.environment_state`` (:mod:`vla_agent.command_input`), for a planner-guided
    policy that reads no language: ``data/`` is then rewritten with that column (small: no
    images in it) and ``meta/info.json`` and ``meta/stats.json`` describe it.
    """
    import pandas as pd

    dataset, view = Path(dataset).resolve(), Path(view)
    if view.exists():
        shutil.rmtree(view)
    (view / "meta").mkdir(parents=True)
    for name in os.listdir(dataset):
        src = dataset / name
        if name == "meta" or (command_vectors and name == "data"):
            continue
        os.symlink(src, view / name, target_is_directory=src.is_dir())
    for name in os.listdir(dataset / "meta"):
        src = dataset / "meta" / name
        if name == "tasks.parquet":
            continue
        if src.is_dir():
            os.symlink(src, view / "meta" / name, target_is_directory=True)
        else:
            shutil.copy2(src, view / "meta" / name)
    table = pd.read_parquet(dataset / "meta" / "tasks.parquet")
    table = table.sort_values("task_index")
    if list(table["task_index"]) != list(range(len(table))):
        raise FinetuneError(f"{dataset}: meta/tasks.parquet's task_index is not 0..{len(table) - 1}")
    table.index = pd.Index([tasks(str(t)) for t in table.index], name=table.index.name)
    table.to_parquet(view / "meta" / "tasks.parquet")
    if command_vectors:
        _add_command_vectors(dataset, view, [str(t) for t in table.index])
    return view


def _add_command_vectors(dataset: Path, view: Path, task_texts: list[str]) -> None:
    """``view/data``: ``dataset``'s data files with each frame's command vector (task i's is
    ``command_vector(task_texts[i])``), and the feature in the view's info and stats."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq
    from lerobot.datasets.compute_stats import get_feature_stats

    from vla_agent.command_input import (
        COMMAND_FEATURE,
        COMMAND_VECTOR_NAMES,
        CommandError,
        command_vector,
    )

    try:
        vectors = np.stack([command_vector(t) for t in task_texts])
    except CommandError as err:
        raise FinetuneError(f"{dataset}: a task is not a sub-task command, so a policy without language cannot "
                            f"be trained planner-guided on it ({err})") from err
    width = vectors.shape[1]
    every: list[np.ndarray] = []
    for src in sorted((dataset / "data").rglob("*.parquet")):
        table = pq.read_table(src)
        rows = vectors[table.column("task_index").to_numpy()]
        every.append(rows)
        column = pa.FixedSizeListArray.from_arrays(pa.array(rows.ravel(), pa.float32()), width)
        table = table.append_column(COMMAND_FEATURE, column)
        meta = dict(table.schema.metadata or {})
        if b"huggingface" in meta:  # the datasets library's own description of the columns
            hf = json.loads(meta[b"huggingface"])
            hf.setdefault("info", {}).setdefault("features", {})[COMMAND_FEATURE] = {
                "feature": {"dtype": "float32", "_type": "Value"}, "length": width, "_type": "List"}
            meta[b"huggingface"] = json.dumps(hf).encode()
            table = table.replace_schema_metadata(meta)
        dst = view / "data" / src.relative_to(dataset / "data")
        dst.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, dst)
    info_path = view / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["features"][COMMAND_FEATURE] = {"dtype": "float32", "shape": [width], "names": list(COMMAND_VECTOR_NAMES)}
    info_path.write_text(json.dumps(info, indent=4))
    stats_path = view / "meta" / "stats.json"
    stats = json.loads(stats_path.read_text()) if stats_path.is_file() else {}
    feature_stats = get_feature_stats(np.concatenate(every), axis=(0,), keepdims=False)
    stats[COMMAND_FEATURE] = {k: np.asarray(v).tolist() for k, v in feature_stats.items()}
    stats_path.write_text(json.dumps(stats, indent=4))


def _gripper_convention(dataset: Path) -> str:
    import numpy as np
    import pandas as pd

    files = sorted((dataset / "data").rglob("*.parquet"))
    if not files:
        raise FinetuneError(f"{dataset}/data holds no parquet files")
    frames = pd.concat([pd.read_parquet(f, columns=["observation.state", "action"]) for f in files])
    return infer_gripper_convention(
        np.stack(frames["action"].to_numpy()), np.stack(frames["observation.state"].to_numpy())
    )


# -- the base policy ---------------------------------------------------------------------------


def _coerce(value: str) -> Any:
    try:
        return json.loads(value)
    except json.JSONDecodeError:
        return value


POLICY_INPUTS = ("observation.state", *IMAGE_FEATURES.values(),
                 COMMAND_FEATURE)  # the last: a language-free pg policy's command vector


def build_base(policy_type: str, view: Path, out: Path, action_horizon: int, options: dict[str, str],
               vlm: str | None = None) -> Path:
    """A fresh ``policy_type`` policy for the dataset's features, saved as a LeRobot checkpoint.

    Its inputs are only the env's observations (:data:`POLICY_INPUTS`): a collection also
    holds ``observation.symbolic_state`` and, for nsm presets, ``label.*`` ground truth,
    which LeRobot would otherwise make inputs of a policy built from the dataset. SmolVLA
    builds on the VLM ``vlm``; ACT and Diffusion on a ResNet trained from scratch unless
    ``options`` name ``pretrained_backbone_weights`` (offline-safe). Diffusion gets one
    observation step (vla-agent sends one observation per request) and a horizon that
    holds ``action_horizon`` actions.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.datasets.utils import dataset_to_policy_features
    from lerobot.policies.factory import (
        get_policy_class,
        make_policy_config,
        make_pre_post_processors,
    )

    meta = LeRobotDatasetMetadata("local/vla-agent-view", root=view)
    features = dataset_to_policy_features(meta.features)
    kwargs: dict[str, Any] = {"push_to_hub": False, "device": "cpu",
                              "input_features": {k: v for k, v in features.items() if k in POLICY_INPUTS},
                              "output_features": {k: v for k, v in features.items() if k == "action"}}
    if policy_type == "smolvla":
        if vlm is None:
            raise FinetuneError("SmolVLA without --base needs --vlm (a Hub id, or a `vla-agent backbone` directory)")
        has_weights = any((Path(vlm) / n).is_file() for n in ("model.safetensors", "model.safetensors.index.json"))
        kwargs.update(vlm_model_name=vlm, load_vlm_weights=has_weights or not Path(vlm).exists(),
                      chunk_size=action_horizon, n_action_steps=action_horizon)
    elif policy_type == "act":
        kwargs.update(chunk_size=action_horizon, n_action_steps=action_horizon, pretrained_backbone_weights=None)
    elif policy_type == "diffusion":
        factor = 2 ** len(_coerce(options.get("down_dims", "[512, 1024, 2048]")))  # the U-Net's downsampling
        horizon = factor * -(-action_horizon // factor)  # LeRobot wants a multiple of it
        kwargs.update(n_obs_steps=1, horizon=horizon, n_action_steps=action_horizon, pretrained_backbone_weights=None)
    else:
        raise FinetuneError(f"--policy {policy_type} fine-tunes a pretrained policy: pass --base")
    kwargs.update({k: _coerce(v) for k, v in options.items()})
    try:
        config = make_policy_config(policy_type, **kwargs)
    except (TypeError, ValueError) as err:
        raise FinetuneError(f"{policy_type} config: {err}") from err
    policy = get_policy_class(policy_type)(config)
    out.mkdir(parents=True, exist_ok=True)
    policy.save_pretrained(out)
    pre, post = make_pre_post_processors(config, dataset_stats=meta.stats)
    pre.save_pretrained(out)
    post.save_pretrained(out)
    return out


# -- lerobot-train -----------------------------------------------------------------------------


def lerobot_train_args(cfg: FinetuneConfig, view: Path, base: Path, train_dir: Path,
                       camera_map: dict[str, str] | None = None) -> list[str]:
    """The ``lerobot-train`` arguments for ``cfg`` (module docstring, step 3); ``camera_map``:
    our camera features -> a pretrained base's (:mod:`vla_agent.base_policy`)."""
    args = [f"--dataset.repo_id=local/{cfg.dataset.name}", f"--dataset.root={view}",
            f"--output_dir={train_dir}", f"--steps={cfg.steps}", f"--batch_size={cfg.batch_size}",
            f"--save_freq={cfg.save_freq}", f"--log_freq={cfg.log_freq}", f"--seed={cfg.seed}",
            f"--num_workers={cfg.num_workers}", "--wandb.enable=false", "--policy.push_to_hub=false",
            f"--policy.device={cfg.device}",
            "--use_policy_training_preset=false", "--optimizer.type=adamw", f"--optimizer.lr={cfg.lr}",
            f"--optimizer.betas=[{PAPER['betas'][0]},{PAPER['betas'][1]}]",
            f"--optimizer.weight_decay={PAPER['weight_decay']}",
            f"--optimizer.grad_clip_norm={PAPER['grad_clip_norm']}",
            "--scheduler.type=cosine_decay_with_warmup", f"--scheduler.peak_lr={cfg.lr}",
            f"--scheduler.decay_lr={cfg.lr / 10}", f"--scheduler.num_warmup_steps={cfg.warmup_steps}",
            f"--scheduler.num_decay_steps={cfg.steps}"]
    args.append(f"--policy.path={base}")
    if camera_map:
        args.append(f"--rename_map={json.dumps(camera_map)}")
    if cfg.lora_r is not None:
        args += ["--peft.method_type=LORA", f"--peft.r={cfg.lora_r}"]
    return args


def _lerobot_train_cmd() -> list[str]:
    """``lerobot-train``, through :mod:`vla_agent.lerobot_train` (LeRobot 0.4.4's LoRA resume fixed)."""
    try:
        import lerobot.scripts.lerobot_train  # noqa: F401
    except ImportError as err:
        raise FinetuneError(f"LeRobot is not installed: pip install 'vla-agent[lerobot]' ({err})") from err
    return [sys.executable, "-m", "vla_agent.lerobot_train"]


class StoppedBySigterm(Exception):
    """The fine-tuning was stopped by a SIGTERM (``kill PID``, a job scheduler's stop), passed on
    to lerobot-train, which ended; the caller ends as a process killed by SIGTERM does."""


@contextlib.contextmanager
def _forwarding_sigterm(proc: subprocess.Popen, received: list[int] | None = None) -> Iterator[None]:
    """While the block runs, a SIGTERM to this process is passed on to ``proc`` (which then
    stops as it would itself, e.g. lerobot-train after its last checkpoint) instead of ending
    this process at once and leaving ``proc`` running without it; ``received`` gets the signal."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def forward(signum: int, _frame: object) -> None:
        if received is not None:
            received.append(signum)
        proc.send_signal(signum)

    previous = signal.signal(signal.SIGTERM, forward)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _run_logged(cmd: Sequence[str], log: Path) -> int:
    """Run ``cmd``, its output both on this terminal (LeRobot's progress bar) and in ``log``.

    A Ctrl-C reaches ``cmd`` too (the terminal signals both); its output is read to the end,
    so what it printed while stopping is in ``log``, and then the KeyboardInterrupt is raised."""
    interrupted = False
    terminated: list[int] = []
    with open(log, "ab") as fh:
        fh.write(("+ " + " ".join(cmd) + "\n").encode())
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        assert proc.stdout is not None
        with _forwarding_sigterm(proc, terminated):
            while True:
                try:
                    chunk = proc.stdout.read1(4096)
                except KeyboardInterrupt:
                    interrupted = True
                    continue  # the command got it too: keep reading until it ends
                if not chunk:
                    break
                fh.write(chunk)
                sys.stderr.buffer.write(chunk)
                sys.stderr.flush()
            rc, late = _wait_through_ctrl_c(proc)
    if interrupted or late:
        raise KeyboardInterrupt
    if terminated:
        raise StoppedBySigterm(f"lerobot-train stopped on SIGTERM (exit status {rc})")
    return rc


def _wait_through_ctrl_c(proc: subprocess.Popen) -> tuple[int, bool]:
    """``proc``'s exit status once it has ended, and whether a Ctrl-C came meanwhile (the
    terminal signals ``proc`` too, so it ends by itself; waiting on lets it finish writing)."""
    interrupted = False
    while True:
        try:
            return proc.wait(), interrupted
        except KeyboardInterrupt:
            interrupted = True


def _assemble(cfg: FinetuneConfig, train_dir: Path, base: Path, conventions: Conventions,
              checkpoint: str = "last", policy_dir: Path | None = None) -> Path:
    last = train_dir / "checkpoints" / checkpoint / "pretrained_model"
    if not (last / "config.json").is_file():
        raise FinetuneError(f"lerobot-train wrote no checkpoint ({last}); see {cfg.out / 'train.log'}")
    policy_dir = cfg.out / "policy" if policy_dir is None else Path(policy_dir)
    tmp = policy_dir.with_name(policy_dir.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(last.resolve(), tmp)
    config = json.loads((tmp / "config.json").read_text())
    if config.get("use_peft") and Path(base).is_dir():  # a Hub base stays named in adapter_config.json
        shutil.copytree(base, tmp / "base")
    vlm = config.get("vlm_model_name")
    if vlm and Path(vlm).is_dir():
        shutil.copytree(vlm, tmp / "vlm")
    chunk = int(config.get("n_action_steps", config.get("chunk_size", conventions.replan_interval)))
    from dataclasses import replace

    replace(conventions, replan_interval=min(conventions.replan_interval, chunk)).save(tmp)
    shutil.rmtree(policy_dir, ignore_errors=True)
    os.replace(tmp, policy_dir)
    return policy_dir


_START_FILES = ("dataset_view", "base", "train", MANIFEST)  # what a start writes before lerobot-train checkpoints


def _complete(checkpoint: Path) -> bool:
    """LeRobot wrote all of ``checkpoint`` (its ``save_checkpoint`` writes the model, then the
    training state, the scheduler's last): a kill during a save leaves one that is not."""
    state = checkpoint / "training_state"
    needed = [checkpoint / "pretrained_model" / "config.json", state / "training_step.json",
              state / "optimizer_state.safetensors"]
    try:
        scheduler = json.loads((checkpoint / "pretrained_model" / "train_config.json").read_text()).get("scheduler")
    except (OSError, json.JSONDecodeError):
        return False
    if scheduler is not None:
        needed.append(state / "scheduler_state.json")
    return all(p.is_file() for p in needed)


def _repair_last(train_dir: Path) -> None:
    """Point ``checkpoints/last`` at the latest complete checkpoint when it is missing or
    names an incomplete one (LeRobot unlinks and re-creates it after each save, so a kill
    in between, or during the first save, leaves none)."""
    folder = train_dir / "checkpoints"
    last = folder / "last"
    if last.exists() and _complete(last):
        return
    steps = [p for p in sorted(folder.iterdir()) if p.name.isdigit() and _complete(p)] if folder.is_dir() else []
    if not steps:
        return
    if last.is_symlink() or last.exists():
        last.unlink()
    last.symlink_to(steps[-1].name)
    warnings.warn(f"{last} was missing or incomplete (a kill during a checkpoint's save); it now names "
                  f"{steps[-1].name}, the latest complete checkpoint", stacklevel=3)


def _failed_start(out: Path) -> bool:
    """``out`` holds only what a start writes, and no checkpoint and no policy: it failed."""
    if not (out / MANIFEST).is_file() or (out / "train" / "checkpoints" / "last").exists() or (out / "policy").exists():
        return False
    allowed = {*_START_FILES, "train.log", "train.failed.log"}
    return all(p.name in allowed or p.name.startswith("training_energy") for p in out.iterdir())


def _clear_failed_start(out: Path) -> None:
    for name in _START_FILES:
        path = out / name
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)
    if (out / "train.log").exists():
        os.replace(out / "train.log", out / "train.failed.log")


def finetune(cfg: FinetuneConfig, resume: bool = False) -> Path:
    """Run the fine-tuning described in the module docstring; returns ``OUT/policy``."""
    dataset = Path(cfg.dataset)
    info = _read_info(dataset)
    image, data_style = dataset_conventions(dataset, cfg.image_convention, cfg.command_style)
    style = cfg.command_style or data_style
    out = Path(cfg.out)
    train_dir = out / "train"
    manifest_path = out / MANIFEST
    _repair_last(train_dir)
    restarted = _failed_start(out)
    if restarted:
        # a start that failed before its first checkpoint (bad options, a crash in set-up):
        # nothing to resume and nothing worth keeping; its log is kept beside the new one
        warnings.warn(f"{out} holds a training that stopped before its first checkpoint; starting it again "
                      f"(its log: {out / 'train.failed.log'})", stacklevel=2)
        _clear_failed_start(out)
        resume = False
    if cfg.warmup_steps >= cfg.steps:
        warnings.warn(f"--warmup-steps {cfg.warmup_steps} is not less than --steps {cfg.steps}: the learning rate "
                      f"never leaves its warm-up and ends at {cfg.lr * cfg.steps / cfg.warmup_steps:.2g} instead of "
                      f"--lr {cfg.lr:g}; pass a --warmup-steps below --steps", stacklevel=2)
    if resume:
        if not (train_dir / "checkpoints" / "last").exists():
            raise FinetuneError(
                f"--resume: {train_dir / 'checkpoints' / 'last'} does not exist; start without --resume"
            )
        manifest = json.loads(manifest_path.read_text())
        if manifest["config"]["policy"] != cfg.policy or manifest["config"]["mode"] != cfg.mode:
            raise FinetuneError(
                f"--resume: {out} trains {manifest['config']['policy']} in {manifest['config']['mode']} mode,"
                f" not {cfg.policy}/{cfg.mode}"
            )
    elif out.exists() and any(out.iterdir()) and not restarted:  # a restart keeps the failed start's log and energy
        raise FinetuneError(f"{out} is not empty; pass --resume to continue its training or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    if not resume:  # marks OUT as this tool's before anything else is written (see _failed_start)
        manifest_path.write_text(json.dumps({"format": 1, "config": {**asdict(cfg), "dataset": str(dataset),
                                                                     "out": str(out)}, "sessions": 1}, indent=2) + "\n")
    if cfg.policy in PI0_FAMILY:
        from vla_agent.backends.lerobot import check_pi0_support

        try:
            check_pi0_support(cfg.policy)
        except ValueError as err:
            raise FinetuneError(f"{err}; openpi's own `scripts/train.py` fine-tunes pi0 with LoRA") from err
        if cfg.base is None:
            raise FinetuneError(
                f"--policy {cfg.policy} fine-tunes a pretrained policy: pass --base (e.g. lerobot/{cfg.policy}_base)"
            )
    gripper = _gripper_convention(dataset)
    if cfg.mode == "e2e":
        view = make_view(dataset, out / "dataset_view", lambda _task: cfg.prompt)
    else:  # a policy without language reads the command as a vector (vla_agent.command_input)
        view = make_view(dataset, out / "dataset_view", lambda task: restyle_command(task, style),
                         command_vectors=cfg.policy in LANGUAGE_FREE)
    # the frames' own size: at run time the env's frames reach the policy as training showed
    # them (resized only when the env renders another size), not through openpi's 224
    conventions = Conventions(mode=cfg.mode, image=image, command_style=style, gripper=gripper, prompt=cfg.prompt,
                              replan_interval=PAPER["action_horizon"], image_size=_frame_size(info),
                              command_input="vector" if cfg.mode == "pg" and cfg.policy in LANGUAGE_FREE else "text")
    camera_map: dict[str, str] = {}
    if resume:
        base = out / "base"
        camera_map = json.loads(manifest_path.read_text()).get("camera_map", {})
    elif cfg.base is not None:  # a pretrained policy, fitted to our features (vla_agent.base_policy)
        from vla_agent.base_policy import BaseAdaptError, adapt_base

        size = _frame_size(info)
        try:
            base, camera_map = adapt_base(cfg.base, out / "base", (3, size, size), 8, 7, cfg.rename_map)
        except BaseAdaptError as err:
            raise FinetuneError(str(err)) from err
        if camera_map:
            print(f"cameras renamed for the base: {camera_map}", file=sys.stderr)
    else:
        base = build_base(cfg.policy, view, out / "base", cfg.action_horizon, cfg.policy_options, cfg.vlm)
    manifest = {"format": 1, "config": {**asdict(cfg), "dataset": str(dataset), "out": str(out)},
                "conventions": conventions.to_dict(), "camera_map": camera_map, "sessions": 1}
    if resume:
        previous = json.loads(manifest_path.read_text())
        manifest["sessions"] = int(previous.get("sessions", 1)) + 1
        config_path = train_dir / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
        cmd = [*_lerobot_train_cmd(), f"--config_path={config_path}", "--resume=true", f"--steps={cfg.steps}"]
    else:
        cmd = [*_lerobot_train_cmd(), *lerobot_train_args(cfg, view, base, train_dir, camera_map)]
    manifest_path.write_text(json.dumps(manifest, indent=2) + "\n")
    rc = _run_logged(cmd, out / "train.log")
    if rc != 0:
        raise FinetuneError(f"lerobot-train exited with status {rc}; see {out / 'train.log'}")
    return _assemble(cfg, train_dir, base, conventions)


def checkpoint_steps(out: Path) -> list[int]:
    """The training steps ``out`` (a ``finetune`` output) holds complete checkpoints of, in order."""
    folder = Path(out) / "train" / "checkpoints"
    if not folder.is_dir():
        return []
    return sorted(int(p.name) for p in folder.iterdir() if p.name.isdigit() and _complete(p))


def finished_training(out: Path, steps: int) -> int | None:
    """The step of ``out``'s last complete checkpoint when it reached ``steps`` and ``OUT/policy``
    was assembled from a training (a ``--resume`` then has nothing to do); None otherwise."""
    done = checkpoint_steps(out)
    policy = Path(out) / "policy" / "config.json"
    return done[-1] if done and done[-1] >= steps and policy.is_file() else None


def export_checkpoint(out: Path, step: int | None, dest: Path) -> Path:
    """``dest``: a policy directory (as ``OUT/policy``) of the checkpoint at ``step`` of the
    fine-tuning in ``out`` (None: the last), e.g. to evaluate a learning curve's points."""
    out = Path(out)
    manifest_path = out / MANIFEST
    if not manifest_path.is_file():
        raise FinetuneError(f"{out} is not a `vla-agent finetune` output ({manifest_path} is missing)")
    manifest = json.loads(manifest_path.read_text())
    steps = checkpoint_steps(out)
    if not steps:
        raise FinetuneError(f"{out} holds no checkpoint yet ({out / 'train' / 'checkpoints'})")
    if step is not None and step not in steps:
        raise FinetuneError(f"{out} has no checkpoint at step {step}; it has {steps}")
    name = "last" if step is None else f"{step:06d}"
    config = dict(manifest["config"])
    cfg = FinetuneConfig(**{**config, "dataset": Path(config["dataset"]), "out": out})
    base = Path(cfg.base) if cfg.base is not None and not (out / "base").is_dir() else out / "base"
    conventions = Conventions.from_dict(manifest["conventions"])
    return _assemble(cfg, out / "train", base, conventions, checkpoint=name, policy_dir=Path(dest))


def energy_wrapped(out: Path, no_energy: bool, argv: Sequence[str]) -> int | None:
    """Re-run this command under ``energy-meter run`` when it is installed (None: run it here)."""
    exe = Path(sys.executable).with_name("energy-meter")
    meter = str(exe) if exe.exists() else shutil.which("energy-meter")
    if meter is None or no_energy or os.environ.get(CHILD_ENV):
        return None
    # the first name no earlier session of OUT took (a restarted failed start keeps its file too)
    session = 1
    while (out / ("training_energy.json" if session == 1 else f"training_energy.session{session}.json")).exists():
        session += 1
    name = "training_energy.json" if session == 1 else f"training_energy.session{session}.json"
    tmp = Path(os.environ.get("TMPDIR", "/tmp")) / f"vla-finetune-energy-{os.getpid()}.json"
    cmd = [meter, "run", "-o", str(tmp), "--", sys.executable, "-m", "vla_agent.cli", *argv]
    print(f"measuring energy: {' '.join(cmd[:4])} -- ...", file=sys.stderr)
    proc = subprocess.Popen(cmd, env={**os.environ, CHILD_ENV: "1"})
    with _forwarding_sigterm(proc):  # energy-meter passes it on, and writes its document
        rc, _ = _wait_through_ctrl_c(proc)  # energy-meter leaves Ctrl-C to the training, then writes it
    if tmp.exists() and out.is_dir():
        shutil.move(str(tmp), out / name)
        print(f"energy: {out / name} (hanoi-bench report --training LABEL={out / name})", file=sys.stderr)
    return rc
