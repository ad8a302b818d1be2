"""Query sets for VLM planners (the paper's Tables III and IV): pairs of images and their tasks.

``hanoi-bench plan-queries --out DIR`` renders, for each query, an image of the initial and
one of the goal configuration from the env's ``agentview`` camera, and writes
``DIR/manifest.json`` with the configurations, optimal plan lengths and seeds beside them
(format: ``docs/formats/plan_queries.md``). A planner (``vla-agent plan``) reads the set
and writes a plans file that ``hanoi-bench plans`` classifies.

Sets (:func:`query_specs`):

- ``paper``: the paper's 50 queries, 10 image pairs for each of five tower configurations.
  The paper names neither the configurations nor the pairs; its released planner script
  (``planning/vlm/hanoi_vlm_planner.py`` of price-is-not-right/price-is-not-right) reads
  ``init_goal_images_per_config_640x480/{brg,bry,bgy,rgy,brgy}/episode_NNN_agentview_{init,goal}.png``:
  the first and last frames of full-game demonstrations (the tower on the left area moved
  to the right area) of the four 3-of-4 block choices and of the 4-block tower, ten
  episodes each (so ten different block noises and arm starts per configuration). Here
  each pair is the tower on the left and the tower on the right, each rendered after a
  reset with its own seed (:data:`PAPER_CONFIGURATIONS`); 4 x 10 queries have 3 blocks
  (7 moves), 10 have 4 (15 moves).
- ``random``: ``queries`` seeded tasks of blocks 1..``n_blocks`` from a uniformly random
  valid start to the tower on the right area (``goal="tower"``), or to another random
  configuration (``goal="random"``).

Rendering goes through ``gym.make("HanoiRobosuite-v0")`` (``reset(options={"initial": ...,
"goal": ...})``; the goal image is a reset to the goal configuration), so the images are
exactly what an agent sees: upright, the left area on the image's left. A rerun on the
same folder renders only the images still missing (an interrupted render resumes); a
folder made with other options is an error unless ``overwrite``.
"""

from __future__ import annotations

import json
import os
import random
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from hanoi_env.benchmark.errors import BenchmarkError, UsageError
from hanoi_env.spec import AGENTVIEW, check_camera_size
from hanoi_env.task import BLOCKS, Configuration, optimal_distance, sample_configuration

__all__ = [
    "GOALS",
    "MANIFEST",
    "PAPER_CONFIGURATIONS",
    "PAPER_PAIRS",
    "QUERIES_FORMAT",
    "QUERIES_VERSION",
    "QUERY_SETS",
    "QuerySetError",
    "QuerySpec",
    "load_manifest",
    "query_specs",
    "render_queries",
]

QUERIES_FORMAT = "hanoi-plan-queries"
QUERIES_VERSION = 1
MANIFEST = "manifest.json"
IMAGES = "images"
CAMERA = "agentview"
QUERY_SETS = ("paper", "random")
GOALS = ("tower", "random")
# the released script's folder names: the initials of the colours present, smallest first
PAPER_CONFIGURATIONS: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("brg", (1, 2, 3)), ("bry", (1, 2, 4)), ("bgy", (1, 3, 4)), ("rgy", (2, 3, 4)), ("brgy", (1, 2, 3, 4)),
)
PAPER_PAIRS = 10


class QuerySetError(BenchmarkError):
    """A query folder that cannot be read or resumed (the message names the file and the fix)."""


@dataclass(frozen=True)
class QuerySpec:
    """One query: its id, group (a paper configuration, or ``random-N``), task and render seeds."""

    id: str
    group: str
    blocks: tuple[int, ...]
    initial: dict[str, list[int]]
    goal: dict[str, list[int]]
    optimal_moves: int
    initial_seed: int
    goal_seed: int

    @property
    def initial_image(self) -> str:
        return f"{IMAGES}/{self.id}_initial.png"

    @property
    def goal_image(self) -> str:
        return f"{IMAGES}/{self.id}_goal.png"

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "blocks": list(self.blocks), "initial_image": self.initial_image,
                "goal_image": self.goal_image}


def _spec(qid: str, group: str, initial: Configuration, goal: Configuration, seed: int) -> QuerySpec:
    return QuerySpec(qid, group, initial.blocks, initial.to_mapping(), goal.to_mapping(),
                     optimal_distance(initial, goal), seed, seed + 1)


def query_specs(query_set: str = "paper", *, pairs: int = PAPER_PAIRS, n_blocks: int = 4, queries: int = 50,
                seed: int = 0, goal: str = "tower") -> list[QuerySpec]:
    """The queries of ``query_set`` (see the module docstring).

    Query ``q`` renders with seeds ``seed + 2q`` and ``+1``."""
    if query_set not in QUERY_SETS:
        raise UsageError(f"unknown query set {query_set!r}; valid sets are {list(QUERY_SETS)}")
    if goal not in GOALS:
        raise UsageError(f"unknown goal {goal!r}; valid goals are {list(GOALS)}")
    if seed < 0:
        raise UsageError(f"the seed must be >= 0, got {seed}")
    out: list[QuerySpec] = []
    if query_set == "paper":
        if pairs < 1:
            raise UsageError(f"--pairs must be >= 1, got {pairs}")
        for name, ids in PAPER_CONFIGURATIONS:
            for k in range(pairs):
                out.append(_spec(f"{name}-{k:02d}", name, Configuration.tower(ids, "left"),
                                 Configuration.tower(ids, "right"), seed + 2 * len(out)))
        return out
    if not 1 <= n_blocks <= len(BLOCKS):
        raise UsageError(f"--n-blocks must be 1..{len(BLOCKS)}, got {n_blocks}")
    if queries < 1:
        raise UsageError(f"--queries must be >= 1, got {queries}")
    ids = list(range(1, n_blocks + 1))
    for q in range(queries):
        rng = random.Random(seed * 1_000_003 + q)
        target = Configuration.tower(ids, "right") if goal == "tower" else sample_configuration(ids, rng)
        start = sample_configuration(ids, rng, exclude=[target])
        out.append(_spec(f"r{n_blocks}-{q:03d}", f"random-{n_blocks}", start, target, seed + 2 * q))
    return out


def _options(query_set: str, pairs: int, n_blocks: int, queries: int, seed: int, goal: str,
             camera_size: int) -> dict[str, Any]:
    opts: dict[str, Any] = {"set": query_set, "seed": seed, "camera_size": camera_size}
    if query_set == "paper":
        opts["pairs"] = pairs
    else:
        opts.update(n_blocks=n_blocks, queries=queries, goal=goal)
    return opts


def _manifest(specs: Sequence[QuerySpec], options: Mapping[str, Any]) -> dict[str, Any]:
    from hanoi_env import __version__
    from hanoi_env.benchmark.results import now

    size = int(options["camera_size"])
    return {
        "format": QUERIES_FORMAT, "version": QUERIES_VERSION, "hanoi_env_version": __version__, "created_at": now(),
        "set": options["set"], "options": dict(options), "camera": CAMERA, "image_size": [size, size],
        "orientation": "upright",
        "orientation_note": "rows top to bottom as the camera sees the scene (the env's observation, not the raw "
                            "OpenGL frame); the left area is on the image's left, the right area on its right",
        "palette": [{"id": b.id, "colour": b.colour, "half_size": b.half_size} for b in BLOCKS.values()],
        "commands": ["Pick the {colour} block.", "Place the {colour} block in the {left|middle|right} area.",
                     "Place the {colour} block on the {colour} block."],
        "queries": [s.to_dict() for s in specs],
    }


def load_manifest(directory: Path | str) -> dict[str, Any]:
    """The manifest of a query folder (:class:`QuerySetError` if it is missing or of another format)."""
    path = Path(directory) / MANIFEST
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise QuerySetError(f"{path} is missing: not a query folder (write one with `hanoi-bench plan-queries "
                            f"--out {directory}`)") from None
    except (OSError, json.JSONDecodeError) as err:
        raise QuerySetError(f"cannot read {path}: {err}") from err
    if not isinstance(doc, dict) or doc.get("format") != QUERIES_FORMAT:
        raise QuerySetError(f"{path}: not a {QUERIES_FORMAT} manifest")
    if doc.get("version") != QUERIES_VERSION:
        raise QuerySetError(f"{path}: format version {doc.get('version')!r}; this hanoi-env reads {QUERIES_VERSION}")
    return doc


def _write_png(path: Path, image) -> None:
    import cv2

    tmp = path.with_name(path.name + ".tmp.png")
    if not cv2.imwrite(str(tmp), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
        raise QuerySetError(f"cannot write {path}")
    os.replace(tmp, path)  # a PNG that exists is complete: an interrupted render resumes cleanly


def render_queries(out: Path | str, query_set: str = "paper", *, pairs: int = PAPER_PAIRS, n_blocks: int = 4,
                   queries: int = 50, seed: int = 0, goal: str = "tower", camera_size: int = 256,
                   overwrite: bool = False, progress: bool = True) -> tuple[Path, int]:
    """Write the query folder ``out``; returns the manifest path and the number of queries rendered now."""
    check_camera_size(camera_size, "--camera-size", UsageError)
    specs = query_specs(query_set, pairs=pairs, n_blocks=n_blocks, queries=queries, seed=seed, goal=goal)
    options = _options(query_set, pairs, n_blocks, queries, seed, goal, camera_size)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is an existing file; --out must name a folder")
    manifest_path = out / MANIFEST
    if manifest_path.exists() and not overwrite:
        old = load_manifest(out)
        if old.get("options") != options:
            diff = sorted(k for k in set(options) | set(old.get("options") or {})
                          if options.get(k) != (old.get("options") or {}).get(k))
            raise QuerySetError(f"{out} holds a query set made with other options ({', '.join(diff)}: "
                                f"{ {k: (old.get('options') or {}).get(k) for k in diff} }); "
                                "give another --out, or --overwrite to replace it")
    if overwrite:  # this set's images and those of the set it replaces
        old_queries = []
        if manifest_path.exists():
            try:
                old_queries = load_manifest(out).get("queries") or []
            except QuerySetError:
                old_queries = []
        rels = {rel for s in specs for rel in (s.initial_image, s.goal_image)}
        rels |= {q.get(k) for q in old_queries if isinstance(q, dict) for k in ("initial_image", "goal_image")
                 if isinstance(q.get(k), str) and q[k].startswith(f"{IMAGES}/") and ".." not in q[k]}
        for rel in rels:
            (out / rel).unlink(missing_ok=True)
        manifest_path.unlink(missing_ok=True)
    (out / IMAGES).mkdir(parents=True, exist_ok=True)
    if not manifest_path.exists():
        manifest_path.write_text(json.dumps(_manifest(specs, options), indent=1) + "\n")
    todo = [s for s in specs if not ((out / s.initial_image).is_file() and (out / s.goal_image).is_file())]
    if not todo:
        return manifest_path, 0
    envs: dict[tuple[int, ...], Any] = {}
    try:
        from tqdm import tqdm

        for s in tqdm(todo, desc=f"rendering {len(todo)} queries", unit="query", disable=not progress):
            env = envs.get(s.blocks)
            if env is None:
                env = envs[s.blocks] = _make_env(s.blocks, camera_size)
            for config, other, seed_, rel in ((s.initial, s.goal, s.initial_seed, s.initial_image),
                                              (s.goal, s.initial, s.goal_seed, s.goal_image)):
                obs, _ = env.reset(seed=seed_, options={"initial": config, "goal": other})
                _write_png(out / rel, obs[AGENTVIEW])
    finally:
        for env in envs.values():
            env.close()
    return manifest_path, len(todo)


def _make_env(blocks: tuple[int, ...], camera_size: int):
    import gymnasium as gym

    import hanoi_env  # noqa: F401  (registers the env)

    return gym.make("HanoiRobosuite-v0", n_blocks=len(blocks), block_ids=list(blocks), cameras=(AGENTVIEW,),
                    camera_size=camera_size)
