"""nsm_agent.skills: features, demonstration cutting, training samples, files, execution."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("diffusers")
pytest.importorskip("safetensors")

from nsm_agent.skills.demonstrations import (  # noqa: E402
    SUBSTEPS,
    Demonstration,
    DemonstrationSet,
    segment_boundaries,
)
from nsm_agent.skills.features import (  # noqa: E402
    CLEARANCE_FLOOR_M,
    FEATURE_NAMES,
    HORIZONTAL_RANGE_M,
    SUBSTEP_FEATURES,
    skill_features,
    skill_features_batch,
)
from nsm_agent.skills.library import SkillExecutor, SkillFileError, SkillLibrary  # noqa: E402
from nsm_agent.skills.training import (  # noqa: E402
    SkillTrainingConfig,
    policy_samples,
    termination_samples,
    train_policy,
    train_termination,
)
from nsm_agent.world import configuration_poses, top_of  # noqa: E402

AREAS = {
    "left": {"kind": "area", "position": [0.0, -0.18, 0.801], "half_size": [0.045, 0.045, 0.0005]},
    "middle": {"kind": "area", "position": [0.0, 0.02, 0.801], "half_size": [0.045, 0.045, 0.0005]},
    "right": {"kind": "area", "position": [0.0, 0.22, 0.801], "half_size": [0.045, 0.045, 0.0005]},
}


def test_features_are_relative_to_the_grip_site_and_the_rotation_is_scipys():
    from scipy.spatial.transform import Rotation

    state = np.array([0.1, 0.2, 1.0, 3.0, 0.1, 0.2, 0.04, -0.04])
    f = skill_features(state, np.array([0.1, 0.25, 0.85]), 0.025, np.array([0.0, -0.18, 0.801]), [0.9, 0.87], 0.801)
    named = dict(zip(FEATURE_NAMES, f, strict=True))
    assert named["moved_dx"] == pytest.approx(0.0) and named["moved_dy"] == pytest.approx(0.05)
    assert named["moved_dz"] == pytest.approx(-0.15)
    assert named["onto_dy"] == pytest.approx(-HORIZONTAL_RANGE_M)  # -0.38 m, saturated
    assert named["onto_dz"] == pytest.approx(-0.199)  # heights never saturate
    assert named["clearance"] == pytest.approx(0.1)  # above the highest other block top, 0.9
    assert named["aperture"] == pytest.approx(0.08)
    m = Rotation.from_rotvec(state[3:6]).as_matrix()
    assert np.allclose(f[-6:], np.r_[m[:, 0], m[:, 1]])
    # no other block: the clearance is the height above the table
    g = skill_features_batch(state[None], np.zeros((1, 3)), 0.02, np.zeros((1, 3)), np.array([np.nan]), 0.801)[0]
    assert g[FEATURE_NAMES.index("clearance")] == pytest.approx(0.199)


def test_lifting_the_whole_scene_leaves_every_feature_unchanged():
    # A pick from the top of a taller stack must look like one from a shorter stack:
    # no feature may carry an absolute height (an eef_height feature once did, and
    # reach-pick descended into a 4-high tower on it).
    state = np.array([0.1, 0.2, 1.0, 3.0, 0.1, 0.2, 0.04, -0.04])
    moved, onto, others = np.array([0.05, -0.1, 0.915]), np.array([0.0, 0.02, 0.801]), [0.895, 0.85]
    base = skill_features(state, moved, 0.02, onto, others, 0.801)
    for lift in (0.045, 0.1):
        up, shift = state.copy(), np.array([0.0, 0.0, lift])
        up[2] += lift
        lifted = skill_features(up, moved + shift, 0.02, onto + shift, [t + lift for t in others], 0.801)
        assert lifted == pytest.approx(base)


def test_the_clearance_saturates_below_and_is_exact_above_its_floor():
    state = np.array([0.0, 0.0, 0.82, 3.0, 0.1, 0.2, 0.04, -0.04])
    names = list(FEATURE_NAMES)
    deep = skill_features(state, np.array([0.0, 0.0, 0.82]), 0.02, np.zeros(3), [0.95, 0.905], 0.801)
    assert deep[names.index("clearance")] == pytest.approx(CLEARANCE_FLOOR_M)  # -0.13 m, floored
    shallow = skill_features(state, np.array([0.0, 0.0, 0.82]), 0.02, np.zeros(3), [0.85], 0.801)
    assert shallow[names.index("clearance")] == pytest.approx(-0.03)


def test_horizontal_offsets_saturate_per_component_and_near_ones_are_exact():
    state = np.array([0.0, 0.0, 1.0, 3.0, 0.1, 0.2, 0.04, -0.04])
    names = list(FEATURE_NAMES)
    for target, expected in (((0.4, -0.02), (HORIZONTAL_RANGE_M, -0.02)),
                             ((-0.3, 0.5), (-HORIZONTAL_RANGE_M, HORIZONTAL_RANGE_M)),
                             ((0.149, -0.003), (0.149, -0.003))):
        f = skill_features(state, np.array([*target, 0.85]), 0.025, np.array([*target, 0.9]), [], 0.801)
        assert [f[names.index("moved_dx")], f[names.index("moved_dy")]] == pytest.approx(expected)
        assert [f[names.index("onto_dx")], f[names.index("onto_dy")]] == pytest.approx(expected)
        assert f[names.index("moved_dz")] == pytest.approx(-0.15)


def test_configuration_poses_stack_blocks_on_their_areas():
    half = {2: 0.0225, 3: 0.025, 4: 0.0275}
    poses = configuration_poses({"left": [4, 3], "middle": [], "right": [2]}, half, AREAS)
    assert poses["block4"]["position"] == pytest.approx([0.0, -0.18, 0.801 + 0.0275])
    assert poses["block3"]["position"] == pytest.approx([0.0, -0.18, 0.801 + 0.055 + 0.025])
    assert top_of("block3", poses)[2] == pytest.approx(0.801 + 0.105)
    assert top_of("right", poses)[2] == pytest.approx(0.801)
    with pytest.raises(ValueError, match="unknown area"):
        configuration_poses({"centre": [2]}, half, AREAS)


def test_segments_are_runs_of_subtask_and_gripper_sign():
    sub = np.array([0, 0, 0, 0, 1, 1, 1])
    grip = np.array([-1, -1, 1, 1, 1, -1, -1.0])
    assert segment_boundaries(sub, grip) == [((0, -1.0), 0, 2), ((0, 1.0), 2, 4), ((1, 1.0), 4, 5), ((1, -1.0), 5, 7)]


def _toy_demos(n: int = 6, seed: int = 0) -> DemonstrationSet:
    """Reach-like demonstrations: in each sub-step feature 0 goes to zero; feature 1 says which sub-step."""
    rng = np.random.default_rng(seed)
    demos = []
    for ep in range(n):
        lengths = [12, 8, 12, 10]
        T = sum(lengths)
        feats = rng.normal(0, 0.01, (T, len(FEATURE_NAMES)))
        acts = np.zeros((T, 7))
        segs, t = {}, 0
        for k, (name, L) in enumerate(zip(SUBSTEPS, lengths, strict=True)):
            segs[name] = (t, t + L)
            dist = np.linspace(0.1, 0.0, L)
            feats[t:t + L, 0] = dist
            feats[t:t + L, 1] = k
            acts[t:t + L, 0] = np.clip(10 * dist, 0, 0.6)
            acts[t:t + L, 6] = 1.0 if k in (1, 2) else -1.0
            if name == "release":
                acts[t + L - 3:t + L, :3] = 0.0  # the arm stands still at the end
            t += L
        demos.append(Demonstration(ep, ("move", "block1", "block2", "left"), "block1", "left", feats, acts, segs))
    return DemonstrationSet(demos, table_z=0.801, areas=AREAS)


def test_policy_and_termination_samples_come_from_their_segments():
    demos = _toy_demos()
    obs, acts = policy_samples(demos, "grasp", n_obs_steps=4, horizon=16)
    assert obs.shape == (6 * 8, 4, len(SUBSTEP_FEATURES["grasp"])) and acts.shape == (6 * 8, 16, 7)
    assert np.all(acts[..., 6] == 1.0)  # only the grasp segment's frames (gripper closed)
    _, y = termination_samples(demos, "reach_pick", positives=3)
    assert y.sum() == 6 * 3 and len(y) == 6 * (12 + 3)
    _, y = termination_samples(demos, "release", positives=3)
    assert y.sum() == 6 * 3  # the trailing still frames of the last sub-step


def _tiny_library(iterations: int = 60) -> SkillLibrary:
    demos = _toy_demos()
    cfg = SkillTrainingConfig(iterations=iterations, batch_size=32, threads=1,
                              diffusion={"backbone": "mlp", "width": 32, "layers": 1})
    lib = SkillLibrary()
    for k, s in enumerate(SUBSTEPS):
        obs, acts = policy_samples(demos, s, 4, 16)
        lib.policies[s], _ = train_policy(obs, acts, cfg, seed=k, substep=s)
        X, y = termination_samples(demos, s, 3)
        lib.terminations[s] = train_termination(X, y, cfg, seed=k, substep=s)
    return lib


def test_library_files_round_trip_and_refuse_other_versions(tmp_path):
    lib = _tiny_library(10)
    lib.save(tmp_path / "skills")
    again = SkillLibrary.load(tmp_path / "skills")
    for s in SUBSTEPS:
        a, b = lib.policies[s].state_dict(), again.policies[s].state_dict()
        assert all(torch.equal(a[k], b[k]) for k in a)
    meta_path = tmp_path / "skills" / "skills.json"
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**meta, "version": 99}))
    with pytest.raises(SkillFileError, match="version"):
        SkillLibrary.load(tmp_path / "skills")
    meta_path.write_text(json.dumps({**meta, "sklearn": "0.0.1"}))
    with pytest.raises(SkillFileError, match=r"scikit-learn 0\.0\.1"):
        SkillLibrary.load(tmp_path / "skills")
    (tmp_path / "skills" / "grasp.safetensors").unlink()
    with pytest.raises(SkillFileError, match=r"grasp\.safetensors"):
        SkillLibrary.load(tmp_path / "skills")


def test_executor_gives_valid_actions_and_hands_over_when_its_termination_fires():
    lib = _tiny_library()
    ex = SkillExecutor(lib, seed=0)
    ex.start("reach_pick")
    far = np.zeros(len(FEATURE_NAMES))
    far[0] = 0.1
    for _ in range(10):
        a = ex.step(far)
        assert a is not None and a.shape == (7,) and a.dtype == np.float32
        assert np.all(np.abs(a) <= 1.0) and a[6] == -1.0
    # in the next sub-step's state the termination fires after `confirm` frames
    there = np.zeros(len(FEATURE_NAMES))
    there[:2] = [0.1, 1.0]  # the first frame of the toy grasp segment
    outs = [ex.step(there) for _ in range(4)]
    assert outs[-1] is None
    with pytest.raises(ValueError, match="valid sub-steps"):
        ex.start("wave")


def test_perceived_positions_replace_labels_through_the_agents_median():
    from nsm_agent.skills.demonstrations import perceived_positions

    labels = np.zeros((4, 5, 3))
    labels[:, 1] = [0.0, 0.0, 0.85]  # block 2 at rest
    perceived = {"episode": np.array([7, 7, 7, 3]), "frame": np.array([0, 1, 3, 0]), "block": np.array([2, 2, 2, 2]),
                 "position": np.array([[0.01, 0, 0.85], [0.03, 0, 0.85], [0.02, 0, 0.86], [9, 9, 9]])}
    out = perceived_positions(labels, 7, perceived, window=3)
    assert out[0, 1, 0] == pytest.approx(0.01)
    assert out[1, 1, 0] == pytest.approx(0.02)  # median of 0.01, 0.03
    assert out[2, 1, 0] == pytest.approx(0.02)  # not seen at frame 2: the last estimates hold
    assert out[3, 1].tolist() == pytest.approx([0.02, 0.0, 0.85])  # median of the last 3
    assert np.all(out[:, 0] == 0)  # blocks never perceived keep their labels


def test_reach_pick_and_grasp_do_not_see_where_the_block_goes():
    """Per-sub-step inputs: reaching for the moved block is the same whatever its support is."""
    lib = _tiny_library(10)
    onto = [FEATURE_NAMES.index(n) for n in ("onto_dx", "onto_dy", "onto_dz")]
    for s in SUBSTEPS:
        assert lib.policies[s].cfg.obs_dim == len(SUBSTEP_FEATURES[s])
    assert not any(n.startswith("onto_") for n in SUBSTEP_FEATURES["reach_pick"] + SUBSTEP_FEATURES["grasp"])
    assert set(SUBSTEP_FEATURES["reach_place"]) == set(FEATURE_NAMES)
    a_feat = np.zeros(len(FEATURE_NAMES))
    a_feat[0] = 0.1
    b_feat = a_feat.copy()
    b_feat[onto] = [0.3, -0.2, 0.05]
    runs = []
    for f in (a_feat, b_feat):
        ex = SkillExecutor(lib, seed=3)
        ex.start("reach_pick")
        runs.append([ex.step(f) for _ in range(5)])
    assert all(np.array_equal(x, y) for x, y in zip(*runs, strict=True))
    ex = SkillExecutor(lib, seed=3)
    ex.start("reach_place")
    assert ex.done_probability(a_feat) >= 0.0  # full features accepted for every sub-step


def test_displaced_copies_of_hand_over_frames_are_far_from_the_target():
    from nsm_agent.skills.training import displaced_negatives

    names = SUBSTEP_FEATURES["reach_pick"]
    X = np.zeros((20, len(names)))
    cfg = SkillTrainingConfig()
    far = displaced_negatives(X, "reach_pick", cfg, np.random.default_rng(0))
    assert len(far) == 20 * cfg.termination_displaced_copies
    r = np.hypot(far[:, names.index("moved_dx")], far[:, names.index("moved_dy")])
    assert np.all((r >= 0.03) & (r <= 0.40))
    place = SUBSTEP_FEATURES["reach_place"]
    far = displaced_negatives(np.zeros((5, len(place))), "reach_place", cfg, np.random.default_rng(0))
    assert np.all(far[:, place.index("moved_dx")] == 0)  # the support moves, not the held block
    assert np.all(np.hypot(far[:, place.index("onto_dx")], far[:, place.index("onto_dy")]) >= 0.03)


def test_fine_copies_resolve_the_last_millimetres():
    from nsm_agent.skills.diffusion import DiffusionConfig, DiffusionPolicy

    policy = DiffusionPolicy(DiffusionConfig(obs_dim=3, action_dim=2, backbone="mlp", width=16, layers=1,
                                             fine_features=(0, 2), fine_scale=0.03))
    policy.fit_normalisation(np.array([[-0.4, 0.0, -0.4], [0.4, 1.0, 0.4]]), np.array([[-1.0, -1.0], [1.0, 1.0]]))
    enc = policy._encode(torch.tensor([[0.003, 0.5, -0.5]]))
    assert enc.shape == (1, 5)
    assert enc[0, 3].item() == pytest.approx(0.1)  # 3 mm is a tenth of the fine range
    assert enc[0, 4].item() == -1.0  # clipped
    assert abs(enc[0, 0].item()) < 0.02  # and a hundredth of the coarse one
    with pytest.raises(ValueError, match="fine_features"):
        DiffusionConfig(obs_dim=3, action_dim=2, fine_features=(5,))


def test_a_mirrored_demonstration_is_the_mirror_scene_seen_by_the_features():
    """mirrored() equals computing the features in the world mirrored across y = 0."""
    from scipy.spatial.transform import Rotation

    from nsm_agent.skills.demonstrations import mirrored

    rng = np.random.default_rng(0)
    M = np.diag([1.0, -1.0, 1.0])
    rots = Rotation.from_euler("xyz", rng.uniform(-0.4, 0.4, (6, 3))) * Rotation.from_rotvec([np.pi, 0, 0])
    eef = rng.uniform([-0.1, -0.3, 0.85], [0.1, 0.3, 1.0], (6, 3))
    moved = rng.uniform([-0.1, -0.3, 0.82], [0.1, 0.3, 0.9], (6, 3))
    onto = rng.uniform([-0.1, -0.3, 0.8], [0.1, 0.3, 0.9], (6, 3))
    fingers = rng.uniform(0.0, 0.04, (6, 2))
    highest = np.full(6, 0.85)

    def feats(sign: float, R) -> np.ndarray:
        m = np.diag([1.0, sign, 1.0])
        state = np.c_[eef @ m, R.as_rotvec(), fingers]
        return skill_features_batch(state, moved @ m, 0.025, onto @ m, highest, 0.8)

    mirror_rots = Rotation.from_matrix(M @ rots.as_matrix() @ M)
    actions = rng.uniform(-1, 1, (6, 7))
    demo = Demonstration(0, ("move", "block1", "block2", "left"), "block1", "left", feats(1.0, rots), actions,
                         {s: (0, 6) for s in SUBSTEPS})
    m = mirrored(demo)
    np.testing.assert_allclose(m.features, feats(-1.0, mirror_rots), atol=1e-9)
    assert np.array_equal(m.actions[:, [0, 2, 4, 6]], actions[:, [0, 2, 4, 6]])
    assert np.array_equal(m.actions[:, [1, 3, 5]], -actions[:, [1, 3, 5]])
    np.testing.assert_allclose(mirrored(m).features, demo.features)
