"""Skill features: the operator's parameter objects relative to the end effector.

A sub-policy of an operator (say ``move(?b ?from ?to)``) sees the world only through the
objects its plan step names by their learned roles, the moved block and what it goes
onto, plus proprioception, so one set of skills serves 3, 4 and 5 blocks:

| name | meaning |
|---|---|
| ``moved_dx/dy/dz`` | moved block centre minus the grip site (world frame, metres) |
| ``onto_dx/dy/dz`` | top centre of what it goes onto (a block's top face, an area's surface) minus the grip site |
| ``moved_half`` | half size of the moved block (metres) |
| ``clearance`` | grip site height above the highest other block top (or the table): its margin over what it can hit |
| ``aperture`` | finger opening, ``state[6] - state[7]`` |
| ``r00 ... r21`` | first two columns of the hand's rotation matrix (continuous, unlike axis-angle near pi) |

The clearance is a maximum over all blocks, not a parameter: it has the same meaning
for any number of blocks, and it is what the demonstrator's transit height depends on.

No feature is an absolute height: lifting the whole scene (a taller stack under the
parameter objects) leaves every feature unchanged (the clearance over a bare table aside),
so a pick from the top of a 4-high tower looks like one from the top of a 3-high tower.
The grip site's height above the table would be a shortcut for where the block is (in
3-block demonstrations the two go together): a reach-pick that learns it ignores
``moved_dz`` and descends into a taller tower.

The clearance saturates below at :data:`CLEARANCE_FLOOR_M`: how far the grip site is
below the highest other top does not change what to do there (descend to the block, lift
it), but a 4-block game's picks from the table beside a 3-high stack go below -13 cm,
where 3-block demonstrations never go (-9 cm at most).

The horizontal offsets (``moved_dx/dy``, ``onto_dx/dy``) saturate at
:data:`HORIZONTAL_RANGE_M` per component: beyond a few centimetres the demonstrator's
commands are saturated too (it clips each component of ``12 x error`` at 0.6), so a
target 40 cm away asks for the same motion as one 15 cm away, which the demonstrations
show often. A game's pick often starts 40 cm from its block (over the area of the last
place), where the collection's arm starts give only the tail of their distribution.

Each sub-step sees only the features its motion depends on (:data:`SUBSTEP_FEATURES`), so
that nothing else can become a shortcut:

- reach-pick and grasp do not see ``onto_*`` (where the block will go does not matter yet;
  a reach-pick that saw it descended in place at supports seen only from elsewhere);
- reach-place and release see both the held block's offset and the support;
- release does not see the clearance: in 3-block demonstrations the retract after a table
  place ends 16 cm over it with a 5-10 cm clearance, so either explains the end; beside a
  3-high stack a policy and a termination that picked different ones disagree (the arm
  stops where the policy ends, and the termination never fires);
- reach-pick does not see ``moved_half`` (the demonstrator aims at the centre, and 45 of
  nsm-50's 50 demonstrations move block 1 or 2, so a rarely seen size must not matter).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["CLEARANCE_FLOOR_M", "FEATURE_NAMES", "FINE_FEATURES", "HORIZONTAL_NAMES", "HORIZONTAL_RANGE_M",
           "POSITION_NAMES", "SUBSTEP_FEATURES", "SUBSTEP_TARGET", "feature_columns", "saturate_features",
           "skill_features", "skill_features_batch"]

FEATURE_NAMES: tuple[str, ...] = (
    "moved_dx", "moved_dy", "moved_dz", "onto_dx", "onto_dy", "onto_dz", "moved_half",
    "clearance", "aperture", "r00", "r10", "r20", "r01", "r11", "r21",
)
# Features that carry perceived positions (noised during training, as perception errs)
POSITION_NAMES: tuple[str, ...] = ("moved_dx", "moved_dy", "moved_dz", "onto_dx", "onto_dy", "onto_dz", "clearance")
# Relative positions the policies also see at fine resolution (DiffusionConfig.fine_features)
FINE_FEATURES: tuple[str, ...] = ("moved_dx", "moved_dy", "moved_dz", "onto_dx", "onto_dy", "onto_dz")
# Horizontal offsets to the parameter objects, saturated at HORIZONTAL_RANGE_M per component.
# 15 cm: the demonstrator's commands saturate beyond 5 cm, and a 16-step action chunk covers
# about 7 cm at full speed, so a chunk starting 15 cm away is all at full speed as well.
HORIZONTAL_NAMES: tuple[str, ...] = ("moved_dx", "moved_dy", "onto_dx", "onto_dy")
HORIZONTAL_RANGE_M = 0.15
# The clearance saturates below at -6 cm (nsm-50's 5th percentile in grasp and release frames)
CLEARANCE_FLOOR_M = -0.06
_PICK = tuple(n for n in FEATURE_NAMES if not n.startswith("onto_"))
SUBSTEP_FEATURES: dict[str, tuple[str, ...]] = {
    "reach_pick": tuple(n for n in _PICK if n != "moved_half"), "grasp": _PICK,
    "reach_place": FEATURE_NAMES, "release": tuple(n for n in FEATURE_NAMES if n != "clearance"),
}
# The parameter object whose relative position decides that a sub-step is over
SUBSTEP_TARGET: dict[str, str] = {"reach_pick": "moved", "grasp": "moved", "reach_place": "onto", "release": "onto"}


def feature_columns(substep: str) -> list[int]:
    """Indices into :data:`FEATURE_NAMES` of what ``substep``'s policy and termination see."""
    if substep not in SUBSTEP_FEATURES:
        raise ValueError(f"unknown sub-step {substep!r}; valid sub-steps are {list(SUBSTEP_FEATURES)}")
    return [FEATURE_NAMES.index(n) for n in SUBSTEP_FEATURES[substep]]


def saturate_features(x: np.ndarray, names: Sequence[str] = FEATURE_NAMES) -> np.ndarray:
    """``x`` (..., len(names)) with its horizontal offsets clipped to +-HORIZONTAL_RANGE_M and
    its clearance floored at CLEARANCE_FLOOR_M (columns not in ``names`` are skipped)."""
    out = np.array(x, dtype=np.float64, copy=True)
    idx = [i for i, n in enumerate(names) if n in HORIZONTAL_NAMES]
    out[..., idx] = np.clip(out[..., idx], -HORIZONTAL_RANGE_M, HORIZONTAL_RANGE_M)
    if "clearance" in names:
        i = list(names).index("clearance")
        out[..., i] = np.maximum(out[..., i], CLEARANCE_FLOOR_M)
    return out


def _rotation_columns(rotvec: np.ndarray) -> np.ndarray:
    """(N, 3) axis-angle -> (N, 6): the first two columns of the rotation matrices (Rodrigues)."""
    theta = np.linalg.norm(rotvec, axis=1, keepdims=True)
    safe = np.where(theta < 1e-9, 1.0, theta)
    k = rotvec / safe
    kx, ky, kz = k[:, 0], k[:, 1], k[:, 2]
    c, s = np.cos(theta[:, 0]), np.sin(theta[:, 0])
    v = 1 - c
    r00, r10, r20 = c + kx * kx * v, kz * s + kx * ky * v, -ky * s + kx * kz * v
    r01, r11, r21 = kx * ky * v - kz * s, c + ky * ky * v, kx * s + ky * kz * v
    return np.stack([r00, r10, r20, r01, r11, r21], axis=1)


def skill_features_batch(state: np.ndarray, moved: np.ndarray, moved_half: np.ndarray | float,
                         onto_top: np.ndarray, highest_other_top: np.ndarray, table_z: float) -> np.ndarray:
    """Features of N frames: ``state`` (N, 8), block centre ``moved`` (N, 3), ``onto_top`` (N, 3),
    ``highest_other_top`` (N,) (NaN where no other block), the table height."""
    state = np.asarray(state, dtype=np.float64).reshape(-1, 8)
    eef = state[:, :3]
    n = len(state)
    half = np.broadcast_to(np.asarray(moved_half, dtype=np.float64), (n,))
    highest = np.asarray(highest_other_top, dtype=np.float64).reshape(n)
    obstacle = np.where(np.isnan(highest), table_z, np.maximum(highest, table_z))
    return saturate_features(np.column_stack([
        np.asarray(moved, dtype=np.float64).reshape(n, 3) - eef,
        np.asarray(onto_top, dtype=np.float64).reshape(n, 3) - eef,
        half,
        eef[:, 2] - obstacle,
        state[:, 6] - state[:, 7],
        _rotation_columns(state[:, 3:6]),
    ]))


def skill_features(state: np.ndarray, moved: np.ndarray, moved_half: float, onto_top: np.ndarray,
                   other_tops: Sequence[float], table_z: float) -> np.ndarray:
    """Features of one frame (``other_tops``: top heights of every block but the moved one)."""
    highest = max(other_tops) if len(other_tops) else np.nan
    return skill_features_batch(state, moved, moved_half, onto_top, np.array([highest]), table_z)[0]
