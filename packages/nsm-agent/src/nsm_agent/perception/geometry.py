"""A camera model of the agentview camera, learned from the labelled frames, as a prior.

The static agentview camera maps a block centre to (about) its blob's centroid: a pinhole
projection ``P`` (3x4), fitted by the direct linear transform (least squares over the
training frames' label positions and blob centroids; the offset between the visible disc
and the block centre is absorbed by the fit). A centroid alone fixes only a viewing ray;
the height comes from the support: a block at rest stands on the table (height ``z0``,
fitted too) plus the blocks seen directly beneath it, so ``z = z0 + 2 * (their half
sizes) + its half size``, and the ray meets that plane at the block's x, y. These three
numbers are extra features for the regressors, which learn where the prior fails (held
blocks, occlusion). Nothing is read from the simulator's model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nsm_agent.perception.features import FEATURE_NAMES

__all__ = ["GeometricPrior"]

_I = {name: i for i, name in enumerate(FEATURE_NAMES)}


@dataclass
class GeometricPrior:
    """Pinhole projection of agentview plus the table height, fitted from training data."""

    projection: np.ndarray  # (3, 4)
    z0: float
    image_size: int = 256

    @classmethod
    def fit(cls, X: np.ndarray, Y: np.ndarray, image_size: int = 256) -> GeometricPrior:
        seen = X[:, _I["agentview_found"]] > 0
        u = X[seen, _I["agentview_cx"]] * image_size
        v = X[seen, _I["agentview_cy"]] * image_size
        # DLT with Hartley's normalisation (centred, unit-scale points on both sides; without
        # it the system is too ill-conditioned for metre and pixel units).
        pts, pix = Y[seen], np.c_[u, v]
        mw, sw = pts.mean(0), np.sqrt(3) / np.mean(np.linalg.norm(pts - pts.mean(0), axis=1))
        mi, si = pix.mean(0), np.sqrt(2) / np.mean(np.linalg.norm(pix - pix.mean(0), axis=1))
        Tw = np.diag([sw, sw, sw, 1.0])
        Tw[:3, 3] = -sw * mw
        Ti = np.diag([si, si, 1.0])
        Ti[:2, 2] = -si * mi
        W = np.c_[(pts - mw) * sw, np.ones(len(pts))]
        un, vn = (u - mi[0]) * si, (v - mi[1]) * si
        zeros = np.zeros_like(W)
        A = np.vstack([np.hstack([W, zeros, -un[:, None] * W]), np.hstack([zeros, W, -vn[:, None] * W])])
        _, _, vt = np.linalg.svd(A, full_matrices=False)
        P = np.linalg.inv(Ti) @ vt[-1].reshape(3, 4) @ Tw
        # table height: blocks with nothing seen beneath them and the lowest support
        ground = seen & (X[:, _I["below_count"]] == 0)
        z0 = float(np.median(Y[ground, 2] - X[ground, _I["half_size"]])) if ground.any() else float(np.min(Y[:, 2]))
        return cls(P, z0, image_size)

    def transform(self, X: np.ndarray) -> np.ndarray:
        """(N, 3) prior positions (NaN where agentview does not see the block)."""
        out = np.full((len(X), 3), np.nan)
        seen = X[:, _I["agentview_found"]] > 0
        if not seen.any():
            return out
        u = X[seen, _I["agentview_cx"]] * self.image_size
        v = X[seen, _I["agentview_cy"]] * self.image_size
        z = self.z0 + 2 * X[seen, _I["below_half_sizes"]] + X[seen, _I["half_size"]]
        P = self.projection
        # solve for x, y with z known: (p1 - u p3) . [x y z 1] = 0 and (p2 - v p3) . [x y z 1] = 0
        r1 = P[0][None, :] - u[:, None] * P[2][None, :]
        r2 = P[1][None, :] - v[:, None] * P[2][None, :]
        a11, a12, b1 = r1[:, 0], r1[:, 1], -(r1[:, 2] * z + r1[:, 3])
        a21, a22, b2 = r2[:, 0], r2[:, 1], -(r2[:, 2] * z + r2[:, 3])
        det = a11 * a22 - a12 * a21
        with np.errstate(divide="ignore", invalid="ignore"):
            x = (b1 * a22 - a12 * b2) / det
            y = (a11 * b2 - b1 * a21) / det
        out[seen] = np.c_[x, y, z]
        return out

    def to_json(self) -> dict:
        return {"projection": self.projection.tolist(), "z0": self.z0, "image_size": self.image_size}

    @classmethod
    def from_json(cls, data: dict) -> GeometricPrior:
        return cls(np.array(data["projection"], dtype=np.float64), float(data["z0"]), int(data["image_size"]))
