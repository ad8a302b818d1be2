"""A tiny waypoint oracle for the environment tests (privileged poses, state mode).

Deliberately independent of ``hanoi_env.expert``: it checks the environment and its
detector, not the expert. It can also perform illegal moves on request.
"""

import numpy as np

AREA_XY = {"left": (0.0, -0.18), "middle": (0.0, 0.02), "right": (0.0, 0.22)}
SAFE_Z = 0.96


def _go(env, obs, target, grip, max_steps=120, tol=0.004):
    info, done = {}, False
    for _ in range(max_steps):
        err = np.asarray(target) - obs["state"][:3]
        if np.linalg.norm(err) < tol:
            break
        a = np.zeros(7, np.float32)
        a[:3] = np.clip(10 * err, -0.5, 0.5)
        a[6] = grip
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            return obs, info, True
    return obs, info, done


def _hold(env, obs, grip, n):
    info = {}
    for _ in range(n):
        a = np.zeros(7, np.float32)
        a[6] = grip
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            return obs, info, True
    return obs, info, False


def move_block(env, obs, block, onto, half_sizes):
    """Pick ``block`` and put it on ``onto`` (an area name or a block id). Returns (obs, info, ended)."""
    steps = []
    p = obs["block_pos"][block - 1]
    steps.append(lambda o: _go(env, o, [p[0], p[1], SAFE_Z], -1))
    steps.append(lambda o: _go(env, o, [p[0], p[1], p[2] - 0.005], -1))
    steps.append(lambda o: _hold(env, o, 1, 12))
    steps.append(lambda o: _go(env, o, [o["state"][0], o["state"][1], SAFE_Z], 1))

    def over_target(o):
        if isinstance(onto, str):
            x, y, top = *AREA_XY[onto], 0.801
        else:
            q = o["block_pos"][onto - 1]
            x, y, top = q[0], q[1], q[2] + half_sizes[onto]
        held = o["block_pos"][block - 1]
        off = o["state"][:3] - held
        o, i, d = _go(env, o, [x + off[0], y + off[1], SAFE_Z], 1)
        if d:
            return o, i, d
        return _go(env, o, [x + off[0], y + off[1], top + half_sizes[block] + 0.004 + off[2]], 1)

    steps.append(over_target)
    steps.append(lambda o: _hold(env, o, -1, 10))
    steps.append(lambda o: _go(env, o, [o["state"][0], o["state"][1], SAFE_Z], -1))
    info = {}
    for s in steps:
        obs, info, ended = s(obs)
        if ended:
            return obs, info, True
    return obs, info, False
