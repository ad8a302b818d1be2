"""Scene appearance (what agents see): the paper's area frames and textured blocks."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

import hanoi_env
from hanoi_env.appearance import (
    AREA_FRAME_SIZE,
    FACE_SIZE,
    block_face_image,
    block_texture_path,
    build_block,
)
from hanoi_env.scene import TABLE_TOP_Z, HanoiTableEnv, area_centre
from hanoi_env.task import AREAS, BLOCKS, Configuration

SIZE = 256


@pytest.fixture(scope="module")
def scene():
    env = HanoiTableEnv(position_noise_std=0.0, seed=0)
    env.reset_to(Configuration.tower([3, 2, 1], "left"), np.random.default_rng(0))
    yield env
    env.close()


def _mj(scene):
    return scene.sim.model._model, scene.sim.data._data


def _area_geoms(m, area):
    prefix = f"area_{area}"
    return [g for g in range(m.ngeom)
            if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g]).startswith(prefix)]


def _aabb(m, d, geoms):
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for g in geoms:
        assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
        corners = np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T * m.geom_size[g]
        world = d.geom_xpos[g] + corners @ d.geom_xmat[g].reshape(3, 3).T
        lo, hi = np.minimum(lo, world.min(0)), np.maximum(hi, world.max(0))
    return lo, hi


def _segment(m, d, camera):
    """Per-pixel geom ids (-1: nothing) of the visual geom groups the agent's renderer draws."""
    from hanoi_env.rendering import VISUAL_GEOM_GROUPS

    opt = mujoco.MjvOption()
    opt.geomgroup[:] = 0
    for g in VISUAL_GEOM_GROUPS:
        opt.geomgroup[g] = 1
    with mujoco.Renderer(m, SIZE, SIZE) as r:
        r.enable_segmentation_rendering()
        r.update_scene(d, camera=camera, scene_option=opt)
        seg = r.render()
    return np.where(seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM, seg[..., 0], -1)


def _project(m, d, camera, point):
    """Pixel (row, col) of a world point in an upright SIZE x SIZE frame of ``camera``."""
    cid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    rel = d.cam_xmat[cid].reshape(3, 3).T @ (np.asarray(point) - d.cam_xpos[cid])  # camera looks along -z
    f = (SIZE / 2) / np.tan(np.deg2rad(m.cam_fovy[cid]) / 2)
    return int(SIZE / 2 - f * rel[1] / -rel[2]), int(SIZE / 2 + f * rel[0] / -rel[2])


def test_area_frames_are_the_papers_semi_transparent_light_grey_frames(scene):
    m, d = _mj(scene)
    for area in AREAS:
        geoms = _area_geoms(m, area)
        assert len(geoms) >= 4, f"{area}: a frame is several walls around a hole"
        for g in geoms:
            assert np.allclose(m.geom_rgba[g], (0.8, 0.8, 0.8, 0.3), atol=0.02)
            assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0, "visual only: nothing collides"
            assert m.geom_group[g] == 1
        lo, hi = _aabb(m, d, geoms)
        size = hi - lo
        assert size[0] == pytest.approx(0.219, abs=0.002), "long side along x (the agentview's depth)"
        assert size[1] == pytest.approx(0.123, abs=0.002)
        assert hi[2] - TABLE_TOP_Z == pytest.approx(0.030, abs=0.002)
        assert lo[2] >= TABLE_TOP_Z - 1e-6, "nothing below the table top"
        assert np.allclose((lo + hi)[:2] / 2, area_centre(area)[:2], atol=1e-6), "centred on the area"
    assert pytest.approx((0.219, 0.123, 0.030)) == AREA_FRAME_SIZE


def test_areas_have_a_hole_where_the_blocks_stand(scene):
    m, d = _mj(scene)
    for area in AREAS:
        c = area_centre(area)
        for g in _area_geoms(m, area):
            local = d.geom_xmat[g].reshape(3, 3).T @ (np.array([c[0], c[1], TABLE_TOP_Z + 0.01]) - d.geom_xpos[g])
            assert np.any(np.abs(local) > m.geom_size[g]), f"{area}: a wall covers the area's centre"
        # the paper's frame: block 5, 2.5 cm off centre (the noise bound), still fits inside the rim;
        # blocks 6 and 7 fit centred (at the noise bound they may touch the visual-only rim)
        inner = [np.abs(d.geom_xpos[g][1] - c[1]) - m.geom_size[g][1] for g in _area_geoms(m, area)
                 if m.geom_size[g][0] > m.geom_size[g][1]]
        assert inner, f"{area}: no long walls"
        assert min(inner) > BLOCKS[5].half_size + 0.025
        assert min(inner) > max(s.half_size for s in BLOCKS.values()) + 0.02


def test_agentview_shows_the_table_through_the_empty_areas_and_the_frames(scene):
    m, d = _mj(scene)
    seg = _segment(m, d, "agentview")
    table = {g for g in range(m.ngeom) if "table" in (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "")}
    for area in ("middle", "right"):
        row, col = _project(m, d, "agentview", area_centre(area))
        assert seg[row, col] in table, f"{area}: the table shows through the hole"
        assert np.isin(seg, _area_geoms(m, area)).sum() > 50, f"{area}: its frame is in view"


def test_blocks_are_textured_cubes(scene):
    m, _ = _mj(scene)
    for b, obj in scene.blocks.items():
        for name in obj.visual_geoms:
            g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
            mat = m.geom_matid[g]
            assert mat >= 0, f"block {b}: no material"
            tex = m.mat_texid[mat, mujoco.mjtTextureRole.mjTEXROLE_RGB]
            assert tex >= 0, f"block {b}: material without a texture"
            assert m.tex_type[tex] == mujoco.mjtTexture.mjTEXTURE_CUBE
            assert (m.tex_width[tex], m.tex_height[tex]) == (FACE_SIZE, FACE_SIZE)


def test_agentview_shows_the_black_faces_and_coloured_discs(scene):
    from hanoi_env.rendering import CameraRenderer

    m, d = _mj(scene)
    renderer = CameraRenderer(m, d, SIZE, SIZE)
    try:
        img = renderer.render("agentview").astype(int)
    finally:
        renderer.close()
    seg = _segment(m, d, "agentview")
    for b in (1, 2, 3):
        ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in scene.blocks[b].visual_geoms]
        px = img[np.isin(seg, ids)]
        assert len(px) > 100, f"block {b} is in view"
        black = (px.max(1) < 40).mean()
        rgb = np.array(BLOCKS[b].rgba[:3])
        main = int(np.argmax(rgb))
        coloured = ((px[:, main] > 90) & (px[:, main] > px.max(1) - 1) & (px.min(1) < px[:, main] - 50)).mean()
        assert black > 0.15, f"block {b}: {black:.0%} black pixels; a plain-colour block has none"
        assert coloured > 0.15, f"block {b}: {coloured:.0%} pixels of its colour"


def test_shipped_textures_are_the_generators_and_in_the_package():
    from PIL import Image

    root = Path(hanoi_env.__file__).parent
    for b in BLOCKS:
        path = block_texture_path(b)
        assert path.is_file() and root in path.parents, "shipped inside the package (wheel data)"
        shipped = np.asarray(Image.open(path).convert("RGB")).astype(int)
        assert shipped.shape == (FACE_SIZE, FACE_SIZE, 3)
        assert np.abs(shipped - block_face_image(b)).mean() < 1.0, (
            f"{path.name} is stale: run packages/hanoi-env/scripts/make_block_textures.py"
        )
        assert (shipped[:4, :4] == 0).all(), "black corners"
        centre_ring = shipped[FACE_SIZE // 2, FACE_SIZE // 8]  # on the disc, off the digit
        assert np.abs(centre_ring - np.round(np.array(BLOCKS[b].rgba[:3]) * 255)).max() <= 2


def test_block_builder_leaves_physics_to_the_caller():
    assert build_block(1).density == 1000  # robosuite's default, not set here
    box = build_block(2, density=321.0, friction=[0.7, 0.005, 0.0001])
    assert box.density == 321.0 and list(box.friction) == [0.7, 0.005, 0.0001]
    assert list(box.size) == [BLOCKS[2].half_size] * 3 and box.name == BLOCKS[2].name
