"""Dataset collection: LeRobot format, annotations, node transitions, crash safety, bad input."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("lerobot")

from hanoi_env.collect.presets import episode_specs
from hanoi_env.collect.runner import CollectionError, collect
from hanoi_env.task import AREAS, Configuration


def load(root, repo_id):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(repo_id, root=root, video_backend="pyav")


def decode_state(vec):
    stacks = {a: [] for a in AREAS}
    placed = sorted(((v // 8, v % 8, b) for b, v in zip(range(1, 6), vec, strict=True) if v >= 0))
    for area, _, b in placed:
        stacks[AREAS[area]].append(b)
    return Configuration.from_mapping(stacks)


@pytest.fixture(scope="module")
def nsm_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("nsm") / "ds"
    summary = collect(out, "nsm-50", episodes=2, seed=3, progress=False)
    assert summary.saved == 2
    return out


def test_nsm_preset_loads_with_lerobot(nsm_dataset):
    ds = load(nsm_dataset, "hanoi-env/nsm-50")
    assert ds.meta.total_episodes == 2 and ds.fps == 20
    assert ds.meta.info["fps"] == 20
    item = ds[0]
    assert tuple(item["observation.images.image"].shape) == (3, 256, 256)
    assert tuple(item["observation.images.wrist_image"].shape) == (3, 256, 256)
    assert tuple(item["observation.state"].shape) == (8,) and tuple(item["action"].shape) == (7,)
    assert str(item["observation.state"].dtype) == "torch.float32"
    specs = episode_specs("nsm-50", 2, seed=3)
    recs = [json.loads(x) for x in (nsm_dataset / "hanoi_episodes.jsonl").read_text().splitlines()]
    for ep, spec in enumerate(specs):
        e = ds.meta.episodes[ep]
        first, last = int(e["dataset_from_index"]), int(e["dataset_to_index"]) - 1
        # the symbolic annotation starts at the spec's initial state
        assert (decode_state(ds[first]["observation.symbolic_state"].tolist())
                == Configuration.from_mapping(spec.initial))
        tasks = {ds[i]["task"] for i in range(first, last + 1, 10)} | {ds[last]["task"]}
        assert tasks <= set(recs[ep]["moves"][0]["commands"])
        assert ds[first]["task"].startswith("Pick the ") and ds[last]["task"].startswith("Place the ")
        assert {int(ds[i]["subtask_index"]) for i in (first, last)} == {0, 1}


def test_nsm_preset_has_per_frame_block_labels(nsm_dataset):
    """Perception training labels on every frame, named label.*, never observation.*."""
    import pandas as pd

    ds = load(nsm_dataset, "hanoi-env/nsm-50")
    assert {"label.block_pos", "label.block_present", "label.block_grasped"} <= set(ds.meta.features)
    assert not any(k.startswith("observation.") and "block" in k for k in ds.meta.features)
    recs = [json.loads(x) for x in (nsm_dataset / "hanoi_episodes.jsonl").read_text().splitlines()]
    frames = pd.concat(pd.read_parquet(f) for f in sorted((nsm_dataset / "data").rglob("*.parquet")))
    for ep, rec in enumerate(recs):
        rows = frames[frames["episode_index"] == ep].sort_values("frame_index")
        pos = np.stack(rows["label.block_pos"].to_numpy()).reshape(-1, 5, 3)
        present = np.stack(rows["label.block_present"].to_numpy())
        grasped = np.stack(rows["label.block_grasped"].to_numpy())
        assert len(pos) == rec["steps"]
        ids = sorted(int(b) for b in rec["poses_before"])
        assert present[0].tolist() == [int(b in ids) for b in range(1, 6)]
        assert (present == present[0]).all()
        for b in range(1, 6):
            if b in ids:  # frame 0 is the recorded start pose
                np.testing.assert_allclose(pos[0, b - 1], rec["poses_before"][str(b)], atol=1e-6)
            else:
                assert not pos[:, b - 1].any()
        moved = rec["moves"][0]["block"]
        assert grasped[:, moved - 1].sum() > 20  # carried for a while
        assert grasped[:, [b - 1 for b in range(1, 6) if b != moved]].sum() == 0
        # while carried, the block moves with the gripper (labels follow the block on every frame)
        carried = grasped[:, moved - 1] == 1
        assert np.ptp(pos[carried, moved - 1], axis=0).max() > 0.05


def test_nsm_demonstrations_are_whole_and_start_away_from_home(nsm_dataset):
    """Collection format 3: lossless frames, a seeded arm start, release and retract recorded."""
    import pandas as pd

    from hanoi_env.collect.runner import ARM_START_HIGH, ARM_START_LOW

    info = json.loads((nsm_dataset / "meta" / "info.json").read_text())
    assert info["features"]["observation.images.image"]["dtype"] == "image"  # PNG, not lossy video
    frames = pd.concat(pd.read_parquet(f, columns=["episode_index", "frame_index", "observation.state", "action"])
                       for f in sorted((nsm_dataset / "data").rglob("*.parquet")))
    starts = []
    for ep in range(2):
        rows = frames[frames["episode_index"] == ep].sort_values("frame_index")
        state = np.stack(rows["observation.state"].to_numpy())
        action = np.stack(rows["action"].to_numpy())
        starts.append(state[0, :3])
        assert np.all(state[0, :3] >= np.array(ARM_START_LOW) - 0.012)
        assert np.all(state[0, :3] <= np.array(ARM_START_HIGH) + 0.012)
        # it ends retracted to the transit height, open, standing still (not mid-release)
        assert state[-1, 2] > 0.93 and action[-1, 6] == -1.0
        assert np.abs(action[-5:, :3]).max() < 1e-3
    assert np.linalg.norm(starts[0] - starts[1]) > 0.01  # seeded per episode, not one pose


def test_arm_starts_reach_below_the_transit_height_but_never_into_a_stack():
    """Collection format 4: some starts lie below the 3-block transit height (0.965 m over a
    3-tower), so the expert's rise is demonstrated; none is within 3 cm over a nearby top."""
    from hanoi_env.collect.runner import ARM_START_CLEARANCE, ARM_START_RADIUS, arm_start_target

    tops = np.array([[0.0, -0.18, 0.935], [0.0, -0.18, 0.895], [0.0, -0.18, 0.85], [0.0, 0.22, 0.85]])
    starts = np.array([arm_start_target(seed, tops) for seed in range(400)])
    assert (starts[:, 2] < 0.95).mean() > 0.2
    for start in starts:
        near = np.hypot(*(tops[:, :2] - start[:2]).T) < ARM_START_RADIUS
        if near.any():
            assert start[2] >= tops[near, 2].max() + ARM_START_CLEARANCE - 1e-12
    assert np.array_equal(arm_start_target(7, tops), arm_start_target(7, tops))  # seeded


def test_node_transition_file_matches_the_recorded_states(nsm_dataset):
    data = json.loads((nsm_dataset / "node_transitions.json").read_text())
    assert data["format"] == "hanoi-node-transitions" and data["version"] == 1
    demo = next(g for g in data["graphs"] if g["kind"] == "demonstrations")
    specs = episode_specs("nsm-50", 2, seed=3)
    ids = {n["id"]: n for n in demo["nodes"]}
    for edge, spec in zip(demo["edges"], specs, strict=True):
        src, dst = Configuration.from_mapping(spec.initial), Configuration.from_mapping(spec.goal)
        assert (edge["source"], edge["target"], edge["label"]) == (src.key(), dst.key(), "move")
        assert ids[src.key()]["state"] == src.state_vector(data["block_ids"])
        for b in src.blocks:  # poses as recorded: the block really sat on its area
            pos = ids[src.key()]["objects"][f"block{b}"]["position"]
            area = ids[src.key()]["objects"][src.area_of(b)]["position"]
            assert abs(pos[0] - area[0]) < 0.05 and abs(pos[1] - area[1]) < 0.05
    feasible = [g for g in data["graphs"] if g["kind"] == "feasible"]
    three = [g for g in feasible if len(g["objects"]) == 6]
    two = [g for g in feasible if len(g["objects"]) == 5]
    assert three and all(len(g["nodes"]) == 27 and len(g["edges"]) == 78 for g in three)
    assert two and all(len(g["nodes"]) == 9 and len(g["edges"]) == 24 for g in two)
    assert "rule" not in json.dumps(data).lower()


def test_vla_preset_with_single_prompt_and_png_frames(tmp_path):
    out = tmp_path / "vla"
    summary = collect(out, "vla-300", episodes=2, seed=1, n_blocks=2, prompt="Play Towers of Hanoi", video=False,
                      progress=False)
    assert summary.saved == 2 and summary.failed == 0
    ds = load(out, "hanoi-env/vla-300")
    assert ds.meta.total_episodes == 2
    assert ds.meta.features["observation.images.image"]["dtype"] == "image"
    assert set(ds.meta.tasks.index) == {"Play Towers of Hanoi"}
    e = ds.meta.episodes[0]
    moves = {int(ds[i]["move_index"]) for i in range(int(e["dataset_from_index"]), int(e["dataset_to_index"]), 25)}
    assert max(moves) == 2  # a full 2-block game: 3 moves
    img = ds[0]["observation.images.image"].numpy()
    assert img.shape == (3, 256, 256) and img.min() >= 0.0 and img.max() <= 1.0


def test_existing_output_is_refused_and_settings_checked_on_resume(nsm_dataset, tmp_path):
    with pytest.raises(CollectionError, match="--resume or --overwrite"):
        collect(nsm_dataset, "nsm-50", episodes=2, seed=3, progress=False)
    with pytest.raises(CollectionError, match="different settings"):
        collect(nsm_dataset, "nsm-50", episodes=2, seed=4, resume=True, progress=False)
    with pytest.raises(CollectionError, match="unknown preset"):
        collect(tmp_path / "x", "vla-9000", progress=False)


def test_cli_bad_input_exits_2(tmp_path):
    def run(*args):
        return subprocess.run([sys.executable, "-m", "hanoi_env.cli", *args], capture_output=True, text=True)

    r = run("collect", "--preset", "nope", "--out", str(tmp_path / "a"))
    assert r.returncode == 2 and "invalid choice" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run("collect", "--preset", "nsm-50", "--episodes", "0", "--out", str(tmp_path / "b"))
    assert r.returncode == 2 and "expected an integer >= 1, got 0" in r.stderr and "at least" not in r.stderr


def test_killed_collection_resumes_without_duplicates(tmp_path):
    out = tmp_path / "killed"
    # one worker: then 1.5 s after a record the next episode is being simulated, not saved
    cmd = [sys.executable, "-m", "hanoi_env.cli", "collect", "--preset", "nsm-50", "--episodes", "3",
           "--seed", "5", "--no-video", "--workers", "1", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    records = out / "hanoi_episodes.jsonl"
    deadline = time.time() + 240
    while time.time() < deadline:
        if records.exists() and len(records.read_text().splitlines()) >= 1:
            break
        time.sleep(0.2)
    time.sleep(1.5)  # kill in the middle of the next episode
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = load(out, "hanoi-env/nsm-50")  # what a kill leaves is loadable
    n_partial = partial.meta.total_episodes
    assert 1 <= n_partial < 3
    r = subprocess.run([*cmd, "--resume"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    ds = load(out, "hanoi-env/nsm-50")
    assert ds.meta.total_episodes == 3
    lines = [json.loads(x) for x in records.read_text().splitlines()]
    assert [x["spec"]["index"] for x in lines] == [0, 1, 2]
    assert [x["dataset_episode"] for x in lines] == [0, 1, 2]
    lengths = [int(e["dataset_to_index"]) - int(e["dataset_from_index"]) for e in ds.meta.episodes]
    assert lengths == [x["steps"] for x in lines] and sum(lengths) == ds.meta.total_frames
    starts = [decode_state(ds[int(e["dataset_from_index"])]["observation.symbolic_state"].tolist())
              for e in ds.meta.episodes]
    specs = episode_specs("nsm-50", 3, seed=5)
    assert starts == [Configuration.from_mapping(s.initial) for s in specs]
    assert np.isfinite(ds[0]["action"].numpy()).all()
