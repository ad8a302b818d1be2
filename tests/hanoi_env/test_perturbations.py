"""Perturbations: each changes what it should and nothing else, seeded, recorded; the unperturbed env is unchanged."""

import gymnasium as gym
import numpy as np
import pytest

import hanoi_env  # noqa: F401
from hanoi_env.benchmark.run.runner import EnvConfig
from hanoi_env.benchmark.settings import SETTING_GROUPS, SETTINGS, episode_specs, get_setting
from hanoi_env.perturbations import KINDS, parse_perturbation

SIZE = 64
OPTIONS = {"initial": {"left": [3, 2, 1]}, "goal": {"right": [3, 2, 1]}}
IDLE = np.array([0, 0, 0, 0, 0, 0, -1], np.float32)


def make(perturbation=None, **kw):
    return gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="rgb+state", camera_size=SIZE, max_episode_steps=-1,
                    illegal_move="allow", perturbation=perturbation, **kw)


def episode(env, seed=7, steps=3, actions=None):
    obs, info = env.reset(seed=seed, options=OPTIONS)
    out = [obs]
    for i in range(steps):
        obs, *_ = env.step(IDLE if actions is None else actions[i])
        out.append(obs)
    return out, info


def same(a, b):
    return all(set(x) == set(y) and all(np.array_equal(x[k], y[k]) for k in x) for x, y in zip(a, b, strict=True))


@pytest.fixture(scope="module")
def plain():
    env = make()
    try:
        yield episode(env)
    finally:
        env.close()


def test_magnitudes_are_checked_and_zero_is_off():
    assert parse_perturbation(None) == {} == parse_perturbation({"camera": 0})
    assert parse_perturbation("light") == {"light": 1.0}
    assert list(parse_perturbation({"push": 2, "camera": 0.5})) == ["camera", "push"]  # KINDS order
    with pytest.raises(ValueError, match=r"unknown perturbation kind\(s\) \['fog'\]; choose from \['camera'"):
        parse_perturbation("fog")
    with pytest.raises(ValueError, match="from 0 to 3"):
        parse_perturbation({"light": -1})


def test_an_env_with_magnitude_zero_is_the_unperturbed_env(plain):
    env = make({"camera": 0.0})
    try:
        obs, info = episode(env)
        assert same(obs, plain[0]) and "perturbation" not in info
    finally:
        env.close()


@pytest.mark.parametrize("kind", ["camera", "light", "texture", "shade"])
def test_visual_kinds_change_the_images_and_nothing_else(plain, kind):
    env = make(kind)
    try:
        obs, info = episode(env)
        again, info_again = episode(env)  # the same seed: the same perturbation
        _, info_other = episode(env, seed=8)
    finally:
        env.close()
    assert info["perturbation"]["magnitudes"] == {kind: 1.0}
    assert info["perturbation"] == info_again["perturbation"] != info_other["perturbation"]
    assert same(obs, again)
    for o, p in zip(obs, plain[0], strict=True):
        assert np.array_equal(o["state"], p["state"]) and np.array_equal(o["block_pos"], p["block_pos"])  # physics
        changed = [k for k in ("agentview_image", "wrist_image") if not np.array_equal(o[k], p[k])]
        assert changed, kind
    if kind == "camera":  # both mounts move
        assert set(info["perturbation"]["cameras"]) == {"agentview", "robot0_eye_in_hand"}


def test_model_changes_are_undone_for_the_next_draw(plain):
    """A draw never builds on the last one: the second seed's frame equals a fresh env's."""
    env, fresh = make("camera"), make("camera")
    try:
        episode(env, seed=3)
        a, _ = episode(env, seed=8)
        b, _ = episode(fresh, seed=8)
    finally:
        env.close()
        fresh.close()
    assert same(a, b)


def test_distractors_stand_on_the_table_off_the_areas_and_are_seen():
    env = make("distractors")
    try:
        obs, info = episode(env, steps=20)
        scene = env.unwrapped.scene
        drawn = info["perturbation"]["distractors"]
        assert len(drawn) == 3 and len(scene.distractors) == 3
        for d, obj in zip(drawn, scene.distractors, strict=True):
            pos = scene.sim.data.body_xpos[scene.sim.model.body_name2id(obj.root_body)]
            assert abs(pos[2] - (0.8 + d["half_size"])) < 0.003  # resting on the table top
            assert np.allclose(pos[:2], d["pos"][:2], atol=0.005)
    finally:
        env.close()
    plain_env = make()
    try:
        plain_obs, _ = episode(plain_env, steps=20)
    finally:
        plain_env.close()
    assert not np.array_equal(obs[-1]["agentview_image"], plain_obs[-1]["agentview_image"])
    assert np.allclose(obs[-1]["block_pos"], plain_obs[-1]["block_pos"], atol=1e-4)  # the blocks are not disturbed


def test_action_and_observation_noise_are_seeded():
    actions = [np.array([0.3, 0, 0, 0, 0, 0, -1], np.float32)] * 5
    runs = {}
    for kind in (None, "action_noise", "obs_noise"):
        env = make(kind)
        try:
            runs[kind] = [episode(env, steps=5, actions=actions)[0] for _ in range(2)]
        finally:
            env.close()
    assert same(*runs["action_noise"]) and same(*runs["obs_noise"])
    plain_run = runs[None][0]
    # action noise: another trajectory; observation noise: the same trajectory seen through noise
    assert not np.array_equal(runs["action_noise"][0][-1]["state"], plain_run[-1]["state"])
    noisy = runs["obs_noise"][0]
    assert np.array_equal(noisy[-1]["block_pos"], plain_run[-1]["block_pos"])
    err = np.abs(noisy[-1]["state"][:3] - plain_run[-1]["state"][:3])
    assert 0 < err.max() < 0.01
    diff = noisy[-1]["agentview_image"].astype(int) - plain_run[-1]["agentview_image"].astype(int)
    assert 2 < diff.std() < 6


def test_the_push_happens_once_at_its_drawn_step_and_is_logged():
    env = make({"push": 1.0})
    try:
        obs, info = env.reset(seed=4, options=OPTIONS)
        step = info["perturbation"]["push_step"]
        assert 100 <= step <= 1000
        events, before = [], None
        for i in range(step + 40):
            if i == step:
                before = obs["block_pos"].copy()
            obs, _, _, _, step_info = env.step(IDLE)
            if "perturbation_event" in step_info:
                events.append((i, step_info["perturbation_event"]))
        assert [(i, e["step"]) for i, e in events] == [(step, step)]
        block = events[0][1]["block"]
        assert block == 1  # the only top block of the tower start
        moved = np.linalg.norm(obs["block_pos"][block - 1, :2] - before[block - 1, :2])
        assert moved > 0.02, moved  # pushed off its support's centre
    finally:
        env.close()


def test_robustness_settings_play_their_bases_episodes_perturbed():
    assert SETTING_GROUPS["robustness"] == tuple(f"hanoi{n}-{k.replace('_', '-')}" for n in (3, 4) for k in KINDS)
    s = get_setting("hanoi3-camera")
    assert (s.base, dict(s.perturbation), s.title) == ("hanoi3", {"camera": 1.0}, "3-Block Hanoi, camera")
    for start in ("tower", "random"):
        assert episode_specs("hanoi3-push", start, 5) == episode_specs("hanoi3", start, 5)
    req = type("Req", (), {"obs_mode": "rgb", "cameras": ("agentview_image",)})()
    config = EnvConfig.for_agent(get_setting("hanoi4-light"), req)
    assert config.to_dict()["perturbation"] == {"light": 1.0}
    assert "perturbation" not in EnvConfig.for_agent(SETTINGS["hanoi4"], req).to_dict()
    assert get_setting("hanoi4-light").to_dict()["perturbation"] == {"light": 1.0}


def test_the_report_compares_each_perturbed_run_with_its_unperturbed_base(tmp_path):
    from hanoi_env.benchmark.cli import main
    from hanoi_env.benchmark.report import write_report
    from hanoi_env.benchmark.results import read_results

    out = tmp_path / "r"
    common = ["--agent", "scripted", "--episodes", "2", "--out", str(out), "--max-steps", "300", "--no-energy",
              "--no-progress"]
    assert main(["run", "--setting", "hanoi3,hanoi3-light", *common]) == 0
    header = read_results(out / "scripted_hanoi3-light.jsonl").header
    assert header["setting"]["perturbation"] == {"light": 1.0} and header["env"]["perturbation"] == {"light": 1.0}
    rep = write_report([out], tmp_path / "rep", plots=False)
    md = (tmp_path / "rep" / "robustness.md").read_text()
    (row,) = [line for line in md.splitlines() if "hanoi3-light" in line]
    # the privileged expert reads poses, not images: light costs it nothing, on the same 2 episodes
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[:5] == ["scripted (privileged)", "hanoi3-light", "light x1", "dev", "2"] and cells[7] == "+0.0"
    assert any("Robustness" in s for s in rep.sections)


def test_the_knock_opens_the_gripper_on_the_held_block_once_and_is_logged():
    from hanoi_env.expert import ScriptedExpert

    env = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="state", max_episode_steps=-1, illegal_move="allow",
                   perturbation="knock")
    try:
        obs, info = env.reset(seed=3, options=OPTIONS)
        knock_step = info["perturbation"]["knock_step"]
        assert 100 <= knock_step <= 1000
        expert, base = ScriptedExpert.from_reset_info(info), env.unwrapped
        events, held_before = [], None
        for i in range(knock_step + 400):
            held = base.grasped_blocks()
            obs, _, _, _, step_info = env.step(expert.act(obs))
            if "perturbation_event" in step_info:
                events.append(step_info["perturbation_event"])
                held_before, at = held, i
            if events and i == at + 15:
                assert events[0]["block"] not in base.grasped_blocks()  # out of the gripper
                break
        assert len(events) == 1 and events[0]["kind"] == "knock"
        assert events[0]["step"] == at >= knock_step and events[0]["block"] in held_before
    finally:
        env.close()
