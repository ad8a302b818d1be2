"""Initial-state files: a setting's episodes as simulation states, replayed exactly.

Episodes are defined by seeds (:mod:`hanoi_env.benchmark.settings`), so they are the same
only with the same mujoco, robosuite and sampling code. An init-state file holds, for each
episode, the seeded reset's state one step before its settling ends
(``HanoiRobosuiteEnv.init_state``: MuJoCo's integration state of the arm and every block, and
the robosuite controllers' goals)
beside the episode's seed, initial and goal configuration, as LIBERO ships ``.init`` files
for its tasks. ``hanoi-bench run --init-states FILE`` resets each episode with its seed and
configurations, restores the file's state before the last settling step and runs that step,
so the start and the steps of the same actions are the same bit for bit wherever the file is
read (the test compares them with the seeded reset's).

The files of the test seed set (``--seed-set test``) of every setting and start ship in
``hanoi_env/benchmark/init_state_files/`` (:func:`shipped_init_states`)::

    hanoi-bench init-states --setting hanoi3 --start tower --seed-set test --episodes 50 --out FILE

Format: a NumPy ``.npz`` with ``header`` (JSON: format, version, setting, start, protocol,
seed set, the episode specs, the versions of mujoco and robosuite that wrote it) and one
array per state entry, ``state:NAME`` (episodes x values, float64).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from hanoi_env.benchmark.errors import UsageError
from hanoi_env.benchmark.protocols import DEFAULT_PROTOCOL, get_protocol
from hanoi_env.benchmark.settings import EpisodeSpec, episode_specs, get_setting, setting_key

__all__ = ["InitStates", "apply_init_states", "read_init_states", "shipped_init_states", "states_setting",
           "write_init_states"]

FORMAT, VERSION = "hanoi-init-states", 1
SHIPPED_DIR = Path(__file__).with_name("init_state_files")
SHIPPED_EPISODES = 50  # episodes per shipped file (the most any acceptance row uses)


@dataclass(frozen=True)
class InitStates:
    """A file's episodes (their specs carry ``init_state``) and its header."""

    header: dict[str, Any]
    specs: list[EpisodeSpec]


def write_init_states(path: Path, setting: str, start: str = "tower", episodes: int = SHIPPED_EPISODES,
                      base_seed: int = 0, protocol: str = DEFAULT_PROTOCOL, seed_set: str = "test",
                      progress: bool = True) -> Path:
    """Reset each episode of the setting as the harness does and write the settled states."""
    import gymnasium as gym
    import mujoco
    import robosuite
    from tqdm import tqdm

    import hanoi_env  # noqa: F401  (registers the env)

    s = get_setting(states_setting(setting))  # a perturbed setting's file is its base's
    specs = episode_specs(s, start, episodes, base_seed, protocol, seed_set)
    p = get_protocol(protocol)
    env = gym.make("HanoiRobosuite-v0", n_blocks=s.n_blocks, task=s.task, obs_mode="state",
                   illegal_move=p.illegal_move, max_episode_steps=-1)
    states: dict[str, list[np.ndarray]] = {}
    try:
        for spec in tqdm(specs, desc=f"init states {setting_key(setting, start)}", unit="ep", disable=not progress):
            env.reset(seed=spec.seed, options=spec.reset_options())
            for name, value in env.unwrapped.init_state().items():
                states.setdefault(name, []).append(value)
    finally:
        env.close()
    header = {"format": FORMAT, "version": VERSION, "setting": s.name, "start": start, "protocol": p.name,
              "seed_set": seed_set, "base_seed": base_seed, "episodes": [spec.to_dict() for spec in specs],
              "mujoco": mujoco.__version__, "robosuite": robosuite.__version__}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, header=np.array(json.dumps(header)),
                            **{f"state:{name}": np.stack(values) for name, values in states.items()})
    tmp.replace(path)
    return path


def read_init_states(path: Path) -> InitStates:
    """A file written by :func:`write_init_states` (``UsageError`` for anything else)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["header"]))
            arrays = {k.removeprefix("state:"): z[k] for k in z.files if k.startswith("state:")}
    except (OSError, ValueError, KeyError, json.JSONDecodeError) as e:
        raise UsageError(f"{path} is not an init-state file ({e}); write one with hanoi-bench init-states") from None
    if header.get("format") != FORMAT or header.get("version") != VERSION:
        raise UsageError(f"{path}: format {header.get('format')!r} version {header.get('version')!r}, "
                         f"expected {FORMAT!r} version {VERSION}")
    n = len(header["episodes"])
    if not arrays or any(a.shape[0] != n for a in arrays.values()):
        raise UsageError(f"{path}: {n} episodes but state arrays of {sorted({a.shape[0] for a in arrays.values()})}")
    specs = [replace(EpisodeSpec.from_dict(doc), init_state={k: a[i] for k, a in arrays.items()})
             for i, doc in enumerate(header["episodes"])]
    return InitStates(header, specs)


def apply_init_states(specs: Sequence[EpisodeSpec], init: InitStates, setting: str, start: str,
                      protocol: str, seed_set: str, path: Path | str = "the init-state file") -> list[EpisodeSpec]:
    """``specs`` with the file's states; ``UsageError`` if the file is of another setting,
    start, protocol or seed set, lacks an episode, or disagrees on one."""
    h = init.header
    wanted = {"setting": states_setting(setting), "start": start, "protocol": get_protocol(protocol).name,
              "seed_set": seed_set}
    for key, value in wanted.items():
        if h.get(key) != value:
            raise UsageError(f"{path} holds {key} {h.get(key)!r}, this run {value!r}")
    by_seed = {spec.seed: spec for spec in init.specs}
    out = []
    for spec in specs:
        stored = by_seed.get(spec.seed)
        if stored is None:
            seeds = sorted(by_seed)
            raise UsageError(f"{path} has no episode of seed {spec.seed} (it holds seeds {seeds[0]}-{seeds[-1]}); "
                             "run fewer episodes or write a larger file")
        if (stored.initial, stored.goal) != (spec.initial, spec.goal):
            raise UsageError(f"{path}: episode of seed {spec.seed} starts {stored.initial} -> {stored.goal}, "
                             f"this code {spec.initial} -> {spec.goal}")
        out.append(replace(spec, init_state=stored.init_state))
    return out


def states_setting(setting: str) -> str:
    """The setting whose init-state files serve ``setting``: itself, or a perturbed setting's base
    (its episodes and scene); ``UsageError`` for a perturbation that adds bodies to the scene."""
    from hanoi_env.perturbations import MODEL_KINDS

    s = get_setting(setting)
    added = [k for k, _ in s.perturbation if k in MODEL_KINDS]
    if added:
        raise UsageError(f"{s.name} adds bodies to the scene ({', '.join(added)}): its simulation states do not fit "
                         f"{s.base}'s init-state files; run it without --init-states")
    return s.episodes_of


def shipped_init_states(setting: str, start: str = "tower", seed_set: str = "test") -> Path:
    """The shipped file of a setting and start (test seeds, the paper protocol; a perturbed
    setting's is its base's, :func:`states_setting`)."""
    return SHIPPED_DIR / f"{setting_key(states_setting(setting), start)}_{seed_set}.npz"
