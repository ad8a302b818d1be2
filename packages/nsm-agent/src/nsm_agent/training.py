"""``nsm-agent train``: domain, perception and skills from one NSM collection, resumable.

Stages, each written to the model directory as soon as it is done and recorded in its
manifest (see :mod:`nsm_agent.model` for the layout):

1. ``domain``: the PDDL domain and grounding learned (clingo) from the collection's
   node-transition file;
2. ``perception``: block perception fitted on every frame of every episode (both camera
   streams decoded once, per-frame labels as targets);
3. ``skills``: each demonstration cut into sub-steps by the learned operator's roles,
   its features computed from the labelled positions (or, ``skill_inputs="crossfit"``,
   from cross-fitted perception estimates),
   then one diffusion policy and one termination classifier per sub-step (each saved
   as it finishes, so a killed run loses at most one).

``--resume`` continues after the last finished stage (or sub-step) if the dataset and
settings are the same; without it an existing model directory is refused. The same
dataset and seed give the same model files (weights, trees, domain); only the timing
fields of ``manifest.json`` and ``domain/learning.json`` differ. The command line measures
energy by running the training under ``energy-meter run`` when that is installed
(nsm-agent never imports energy-meter: packages compose through commands and files), into
``training_energy.json`` (``training_energy.sessionN.json`` for resumed sessions).
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from nsm_agent.model import MANIFEST, MODEL_FORMAT, MODEL_VERSION, STAGES
from nsm_agent.skills.training import SkillTrainingConfig

__all__ = ["TrainConfig", "TrainingError", "dataset_hash", "train"]


class TrainingError(ValueError):
    """Bad training input (dataset, output directory, resume mismatch)."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides the model files (recorded in the manifest, checked on resume)."""

    seed: int = 0
    planner: str = "auto"
    domain_time_limit_s: float = 600.0
    # one clingo thread: a parallel search returns whichever optimal model a thread finds
    # first, so the learned predicates' numbering (and the files) would vary between runs
    domain_threads: int = 1
    # what the skills' features are computed from: "labels" (the collection's true block
    # positions, noised) or "crossfit" (2-fold cross-fitted perception estimates through the
    # agent's median filter); labels by default, as cross-fitted inputs trained worse skills
    skill_inputs: str = "labels"

    def __post_init__(self) -> None:
        if self.skill_inputs not in ("labels", "crossfit"):
            raise TrainingError(f"skill_inputs must be 'labels' or 'crossfit', got {self.skill_inputs!r}")
    skills: SkillTrainingConfig = field(default_factory=SkillTrainingConfig)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["skills"] = self.skills.to_dict()
        return d


def dataset_hash(root: str | Path) -> str:
    """SHA-256 over the collection's files (relative paths and contents), ``images/`` excluded."""
    root = Path(root)
    h = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file() and p.relative_to(root).parts[0] != "images"):
        h.update(str(path.relative_to(root)).encode())
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def _versions() -> dict[str, str | None]:
    from importlib import metadata

    out: dict[str, str | None] = {}
    for dist in ("nsm-agent", "torch", "diffusers", "scikit-learn", "numpy", "clingo", "safetensors", "energy-meter"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def _write_json(path: Path, doc: dict[str, Any]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1))
    os.replace(tmp, path)


def _check_dataset(root: Path) -> None:
    from nsm_agent.perception.dataset import LABEL_KEYS

    info = root / "meta" / "info.json"
    if not info.is_file():
        raise TrainingError(f"{root} is not a LeRobot dataset (no meta/info.json); collect one with "
                            "`hanoi-env collect --preset nsm-50 --out DIR`")
    features = json.loads(info.read_text()).get("features", {})
    missing = [k for k in LABEL_KEYS if k not in features]
    if missing:
        raise TrainingError(f"{root} has no NSM training labels {missing}: collect it with an NSM preset "
                            "(hanoi-env collect --preset nsm-50)")
    for f in ("node_transitions.json", "hanoi_collection.json"):
        if not (root / f).is_file():
            raise TrainingError(f"{root} has no {f}: collect it with an NSM preset (hanoi-env collect --preset nsm-50)")


def _start_manifest(dataset: Path, out: Path, config: TrainConfig, resume: bool, overwrite: bool) -> dict[str, Any]:
    digest = dataset_hash(dataset)
    path = out / MANIFEST
    if out.exists() and any(out.iterdir()):
        if overwrite:
            shutil.rmtree(out)
        elif not resume:
            raise TrainingError(f"{out} exists and is not empty: pass --resume to continue its training or "
                                "--overwrite to start again")
        elif not path.is_file():
            raise TrainingError(f"{out} has no {MANIFEST}: it is not a training this command can resume")
        else:
            manifest = json.loads(path.read_text())
            if manifest.get("format") != MODEL_FORMAT or manifest.get("version") != MODEL_VERSION:
                raise TrainingError(f"{path}: written by another nsm-agent model version; use --overwrite")
            diffs = [k for k, a, b in (("dataset hash", manifest.get("dataset", {}).get("sha256"), digest),
                                       ("config", manifest.get("config"), config.to_dict())) if a != b]
            if diffs:
                raise TrainingError(f"cannot resume {out}: {' and '.join(diffs)} differ from this run's; "
                                    "use --overwrite to start again")
            manifest["sessions"] = manifest.get("sessions", 0) + 1
            return manifest
    out.mkdir(parents=True, exist_ok=True)
    return {
        "format": MODEL_FORMAT, "version": MODEL_VERSION,
        "created_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "dataset": {"path": str(dataset.resolve()), "sha256": digest}, "config": config.to_dict(),
        "versions": _versions(), "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
        "sessions": 1, "stages": {}, "skills": {},
    }


def train(dataset: str | Path, out: str | Path, config: TrainConfig | None = None, *, resume: bool = False,
          overwrite: bool = False, progress: bool = True,
          log: Callable[[str], None] = print) -> dict[str, Any]:
    """Train a complete NSM model from ``dataset`` into ``out``; returns the manifest."""
    config = config or TrainConfig()
    dataset, out = Path(dataset), Path(out)
    _check_dataset(dataset)
    manifest = _start_manifest(dataset, out, config, resume, overwrite)
    _write_json(out / MANIFEST, manifest)
    t_session = time.perf_counter()
    try:
        for stage in STAGES:
            if manifest["stages"].get(stage, {}).get("status") == "done":
                log(f"{stage}: done earlier, kept")
                continue
            t0 = time.perf_counter()
            details = _STAGE_FUNCS[stage](dataset, out, config, manifest, progress, log)
            manifest["stages"][stage] = {"status": "done", "seconds": round(time.perf_counter() - t0, 2), **details}
            _write_json(out / MANIFEST, manifest)
    finally:
        manifest.setdefault("session_seconds", []).append(round(time.perf_counter() - t_session, 2))
        _write_json(out / MANIFEST, manifest)
    return manifest


def record_energy_file(out: str | Path, name: str) -> None:
    """Note in the manifest the energy-meter document that measured the latest session."""
    path = Path(out) / MANIFEST
    manifest = json.loads(path.read_text())
    manifest.setdefault("energy", []).append({"session": manifest.get("sessions", 1), "file": name})
    _write_json(path, manifest)


# -- stages ------------------------------------------------------------------------------------


def _stage_domain(dataset: Path, out: Path, config: TrainConfig, manifest, progress, log) -> dict[str, Any]:
    from nsm_agent.symbolic.learned_domain import learn_domain
    from nsm_agent.world import area_poses_from_node_file

    log("domain: learning the PDDL domain from node_transitions.json (clingo)")
    from nsm_agent.symbolic.learner.search import LearnerConfig

    learned = learn_domain(dataset / "node_transitions.json", time_limit=config.domain_time_limit_s,
                           config=LearnerConfig(threads=config.domain_threads))
    tmp = out / "domain.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    learned.save(tmp)
    shutil.rmtree(out / "domain", ignore_errors=True)
    os.replace(tmp, out / "domain")
    _write_json(out / "areas.json", area_poses_from_node_file(dataset / "node_transitions.json"))
    return {"actions": [a.name for a in learned.domain.actions], "training_graph": learned.report.training_graph}


CROSS_FIT = "perception_crossfit.npz"


def _stage_perception(dataset: Path, out: Path, config: TrainConfig, manifest, progress, log) -> dict[str, Any]:
    """Fit perception on every frame; with ``skill_inputs="crossfit"`` also 2-fold cross-fitted
    estimates of every training frame, for skills that learn on what perception gives at run
    time (each episode's blocks as seen by a model that never saw that episode), written to
    ``perception_crossfit.npz`` (episode, frame, block id, position).
    """
    import numpy as np
    from tqdm import tqdm

    from nsm_agent.perception import BlockPerception, NSMDataset, episode_samples

    ds = NSMDataset(dataset)
    parts = []
    for i in tqdm(range(len(ds)), desc="perception: decode + segment", unit="ep", disable=not progress):
        ep = ds.episode(i)
        X, Y, meta = episode_samples(ep, ds.blocks)
        parts.append((ep.index, X, Y, meta))
    X = np.concatenate([p[1] for p in parts])
    Y = np.concatenate([p[2] for p in parts])
    episode = np.concatenate([np.full(len(p[1]), p[0]) for p in parts])
    frame = np.array([m[2] for p in parts for m in p[3]])
    block = np.array([m[0] for p in parts for m in p[3]])
    log(f"perception: fitting on {len(X)} block-frames")
    from nsm_agent.threads import single_openmp_thread

    with single_openmp_thread():  # the trees' float sums depend on OpenMP's thread count: one, always
        model = BlockPerception().fit(X, Y, seed=config.seed)
    tmp = out / "perception.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    model.save(tmp)
    shutil.rmtree(out / "perception", ignore_errors=True)
    os.replace(tmp, out / "perception")
    details: dict[str, Any] = {"block_frames": len(X), "episodes": len(ds)}
    if config.skill_inputs == "crossfit":
        fold = np.isin(episode, sorted(set(episode.tolist()))[::2])
        crossfit = np.zeros_like(Y)
        for held_out in (fold, ~fold):
            with single_openmp_thread():
                half = BlockPerception().fit(X[~held_out], Y[~held_out], seed=config.seed)
            crossfit[held_out] = half.predict(X[held_out])
        np.savez(out / CROSS_FIT, episode=episode, frame=frame, block=block, position=crossfit)
        err = np.linalg.norm(crossfit - Y, axis=1) * 1000
        details.update(crossfit_error_mm_median=round(float(np.median(err)), 2),
                       crossfit_error_mm_p95=round(float(np.percentile(err, 95)), 2))
    return details


def _stage_skills(dataset: Path, out: Path, config: TrainConfig, manifest, progress, log) -> dict[str, Any]:
    import joblib
    import numpy as np
    from tqdm import tqdm

    from nsm_agent.skills.demonstrations import (
        SUBSTEPS,
        load_demonstrations,
        mirrored,
        segment_length_summary,
        start_height_range,
    )
    from nsm_agent.skills.diffusion import DiffusionConfig
    from nsm_agent.skills.features import FEATURE_NAMES
    from nsm_agent.skills.training import (
        policy_samples,
        termination_samples,
        train_policy,
        train_termination,
    )
    from nsm_agent.symbolic.learned_domain import LearnedDomain
    from nsm_agent.threads import single_openmp_thread

    learned = LearnedDomain.load(out / "domain")
    perceived = None
    if config.skill_inputs == "crossfit":
        if not (out / CROSS_FIT).is_file():
            raise TrainingError(f"{out / CROSS_FIT} is missing: train again with --overwrite")
        perceived = dict(np.load(out / CROSS_FIT))
    demos = load_demonstrations(dataset, learned, planner=config.planner, perceived=perceived,
                                progress=lambda eps: tqdm(eps, desc="skills: cut demonstrations", unit="ep",
                                                          disable=not progress))
    if not demos.demonstrations:
        raise TrainingError(f"no usable demonstration in {dataset}: {demos.skipped[:3]}")
    for note in demos.skipped:
        log(f"skills: left out {note}")
    n_demos = len(demos.demonstrations)
    if config.skills.mirror:
        demos.demonstrations += [mirrored(d) for d in demos.demonstrations]
    parts = out / "skills.parts"
    parts.mkdir(exist_ok=True)
    sc = config.skills
    shape = DiffusionConfig(obs_dim=len(FEATURE_NAMES), action_dim=7, **sc.diffusion)
    for k, substep in enumerate(SUBSTEPS):
        if manifest["skills"].get(substep, {}).get("status") == "done" and (parts / f"{substep}.joblib").is_file():
            log(f"skills: {substep} done earlier, kept")
            continue
        t0 = time.perf_counter()
        obs, actions = policy_samples(demos, substep, shape.n_obs_steps, shape.horizon)
        bar = tqdm(total=sc.iterations, desc=f"skills: {substep}", unit="it", disable=not progress)

        def tick(it: int, loss: float, bar=bar) -> None:
            bar.update(1)
            if it % 50 == 0:
                bar.set_postfix(loss=f"{loss:.4f}")

        policy, losses = train_policy(obs, actions, sc, seed=config.seed + k, progress=tick, substep=substep)
        bar.close()
        X, y = termination_samples(demos, substep, sc.termination_positives)
        with single_openmp_thread():
            term = train_termination(X, y, sc, seed=config.seed + k, substep=substep)
        joblib.dump({"policy_state": policy.state_dict(), "config": policy.cfg.to_dict(), "termination": term},
                    parts / f"{substep}.joblib")
        manifest["skills"][substep] = {
            "status": "done", "seconds": round(time.perf_counter() - t0, 2), "samples": len(obs),
            "termination_frames": len(X), "termination_positives": int(y.sum()),
            "loss_first_50": float(sum(losses[:50]) / min(50, len(losses))),
            "loss_last_50": float(sum(losses[-50:]) / min(50, len(losses))),
            **segment_length_summary(demos, substep),
        }
        _write_json(out / MANIFEST, manifest)
    # what the agent's runtime settings depend on (nsm_agent.agent.provenance)
    manifest["runtime"] = {"substep_frames_max": {s: manifest["skills"][s].get("frames_max") for s in SUBSTEPS},
                           "start_heights_m": start_height_range(demos)}
    library = _assemble(parts, SUBSTEPS)
    library.summary = {"demonstrations": n_demos, "mirrored": config.skills.mirror, "skipped": demos.skipped,
                       "per_substep": manifest["skills"]}
    tmp = out / "skills.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    library.save(tmp)
    shutil.rmtree(out / "skills", ignore_errors=True)
    os.replace(tmp, out / "skills")
    shutil.rmtree(parts)
    return {"demonstrations": n_demos, "mirrored": config.skills.mirror, "skipped": len(demos.skipped)}


def _assemble(parts: Path, substeps) -> Any:
    import joblib

    from nsm_agent.skills.diffusion import DiffusionConfig, DiffusionPolicy
    from nsm_agent.skills.library import SkillLibrary

    library = SkillLibrary()
    for substep in substeps:
        part = joblib.load(parts / f"{substep}.joblib")
        policy = DiffusionPolicy(DiffusionConfig(**part["config"]))
        policy.load_state_dict(part["policy_state"])
        library.policies[substep] = policy.eval()
        library.terminations[substep] = part["termination"]
    return library


_STAGE_FUNCS = {"domain": _stage_domain, "perception": _stage_perception, "skills": _stage_skills}
