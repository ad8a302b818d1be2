"""What the cameras see of the task objects: the areas' frames and the blocks' faces.

Vision-language-action policies are trained and evaluated on pixels, so the scene has to
look like the one in the paper's images (``FACTS.md``, "The paper's released environment"):

- **Areas** are semi-transparent light-grey frames (rgba 0.8 0.8 0.8 0.3), a plate with a
  rectangular hole, 0.219 m x 0.123 m outside, the rim 0.03 m high. The paper draws them with
  a ``plate-with-hole`` mesh that only its robosuite fork ships; :func:`build_area_frame`
  builds the same outline from four box geoms (two long walls, two short ones between them,
  so no two transparent geoms overlap and darken the corners). The long side runs along the
  table's x axis, away from the agentview camera: the areas' centres are 0.20 m apart along
  y, so 0.219 m along y would overlap the neighbours, and the paper's agentview images show
  the frames long in depth. The interior is empty (the table shows through), as in those
  images. The frame is visual only (group 1, contype = conaffinity = 0): blocks rest on the
  table top and nothing collides with it, so physics and the detector are unaffected.
- **Blocks** carry a cube texture: each face is black with a disc in the block's colour
  (:data:`hanoi_env.task.BLOCKS`) and the block's number on it. The face images are small
  PNGs shipped in ``hanoi_env/assets/textures`` (``block_<id>.png``), written by
  ``packages/hanoi-env/scripts/make_block_textures.py`` from :func:`block_face_image`; one
  image serves all six faces (MuJoCo's single-file cube texture, as the paper's fork uses:
  the digit comes out rotated on some faces, never mirrored).

Cost in Mesa's software rasteriser (256x256 agentview + wrist frame, measured on 2 cores):
the textures nothing measurable; the frames about 1.5-2 ms per frame pair, nearly all of
it alpha blending of the walls' pixels (opaque walls cost nothing measurable; the 48
triangles per frame are nothing next to the robot's, see :mod:`hanoi_env.meshes`).

:func:`build_block` changes only the look of robosuite's :class:`BoxObject`: every physical
argument (density, friction, solref, ...) is passed through untouched, and robosuite's
defaults (density 1000) apply to whatever the caller leaves out.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from robosuite.models.objects import BoxObject, CompositeObject
from robosuite.utils.mjcf_utils import CustomMaterial

from hanoi_env.task import BLOCKS

__all__ = [
    "AREA_FRAME_RGBA",
    "AREA_FRAME_SIZE",
    "AREA_RIM_THICKNESS",
    "FACE_SIZE",
    "TEXTURE_DIR",
    "area_frame_boxes",
    "block_face_image",
    "block_material",
    "block_texture_path",
    "build_area_frame",
    "build_block",
]

AREA_FRAME_SIZE = (0.219, 0.123, 0.030)  # outer extent along x (depth), y, and rim height (m)
AREA_RIM_THICKNESS = 0.005  # wall thickness (m): the thin double lines of the paper's images
AREA_FRAME_RGBA = (0.8, 0.8, 0.8, 0.3)

TEXTURE_DIR = Path(__file__).parent / "assets" / "textures"
FACE_SIZE = 128  # pixels per face side: a 4-6 cm block covers at most ~40 px at 256x256
_DISC_RADIUS = 0.46  # of the face side: the colour dominates, black corners and a thin ring stay
_DIGIT_HEIGHT = 0.44  # of the face side

# robosuite's own textured cubes (Stack, Lift) use this material: texture once per face,
# mild highlights.
_MATERIAL_ATTRIB = {"texrepeat": "1 1", "specular": "0.4", "shininess": "0.1"}


# -- areas -------------------------------------------------------------------------------------
def area_frame_boxes(
    outer: tuple[float, float, float] = AREA_FRAME_SIZE, rim: float = AREA_RIM_THICKNESS
) -> list[tuple[str, tuple[float, float, float], tuple[float, float, float]]]:
    """The frame's walls as ``(name, centre, half_size)``, relative to the frame's centre.

    The centre is the middle of the footprint at the frame's bottom plane (which sits on the
    table top), so wall centres have z = height / 2. The long walls (along x) run the full
    length; the short walls fit between them.
    """
    lx, ly, h = (float(v) for v in outer)
    if not (0 < 2 * rim < min(lx, ly)) or h <= 0:
        raise ValueError(f"a frame {outer} with rim {rim} has no hole")
    hx, hy, hz = lx / 2, ly / 2, h / 2
    inner_hy = hy - rim
    return [
        ("rim_left", (0.0, -(hy - rim / 2), hz), (hx, rim / 2, hz)),  # -y: image left in agentview
        ("rim_right", (0.0, hy - rim / 2, hz), (hx, rim / 2, hz)),
        ("rim_back", (-(hx - rim / 2), 0.0, hz), (rim / 2, inner_hy, hz)),  # -x: towards the robot
        ("rim_front", (hx - rim / 2, 0.0, hz), (rim / 2, inner_hy, hz)),  # +x: towards agentview
    ]


def build_area_frame(
    name: str,
    outer: tuple[float, float, float] = AREA_FRAME_SIZE,
    rim: float = AREA_RIM_THICKNESS,
    rgba: tuple[float, float, float, float] = AREA_FRAME_RGBA,
) -> CompositeObject:
    """A fixed, visual-only frame (robosuite :class:`CompositeObject`, no joint).

    Its body origin is the footprint's centre at the frame's bottom: place the body at the
    area's centre on the table top. All geoms are robosuite visual geoms (group 1,
    contype 0, conaffinity 0).
    """
    boxes = area_frame_boxes(outer, rim)
    return CompositeObject(
        name=name,
        total_size=[outer[0] / 2, outer[1] / 2, outer[2] / 2],
        geom_types=["box"] * len(boxes),
        geom_sizes=[list(half) for _, _, half in boxes],
        geom_locations=[list(centre) for _, centre, _ in boxes],
        geom_names=[n for n, _, _ in boxes],
        rgba=list(rgba),
        density=None,
        locations_relative_to_center=True,
        joints=None,
        obj_types="visual",
    )


# -- blocks ------------------------------------------------------------------------------------
def block_texture_path(block_id: int) -> Path:
    """The shipped face image of a block."""
    if block_id not in BLOCKS:
        raise ValueError(f"unknown block id {block_id!r}; valid ids are {sorted(BLOCKS)}")
    return TEXTURE_DIR / f"block_{block_id}.png"


def block_face_image(block_id: int, size: int = FACE_SIZE) -> np.ndarray:
    """One face of a block, uint8 (size, size, 3) RGB: a disc in the block's colour on black,
    the block's number centred on it, white, or black on light colours (yellow).

    Drawn with OpenCV, anti-aliased. ``scripts/make_block_textures.py`` writes these to
    :data:`TEXTURE_DIR`; the environment only reads the PNGs.
    """
    import cv2

    rgb = np.array(BLOCKS[block_id].rgba[:3])
    img = np.zeros((size, size, 3), np.uint8)
    c = size / 2
    shift = 4  # cv2 drawing with 4 fractional bits: coordinates in 1/16 pixel
    colour = tuple(int(v) for v in np.round(rgb * 255))
    cv2.circle(img, (round(c * 16), round(c * 16)), round(_DISC_RADIUS * size * 16), colour,
               thickness=-1, lineType=cv2.LINE_AA, shift=shift)
    luminance = float(rgb @ np.array([0.2126, 0.7152, 0.0722]))
    ink = (0, 0, 0) if luminance > 0.65 else (255, 255, 255)
    text = str(block_id)
    font = cv2.FONT_HERSHEY_DUPLEX
    thickness = max(1, round(size / 18))
    (_, h0), _ = cv2.getTextSize(text, font, 1.0, thickness)
    scale = _DIGIT_HEIGHT * size / h0
    (w, h), _ = cv2.getTextSize(text, font, scale, thickness)
    cv2.putText(img, text, (round(c - w / 2), round(c + h / 2)), font, scale, ink, thickness,
                lineType=cv2.LINE_AA)
    return img


def block_material(block_id: int) -> CustomMaterial:
    """A cube texture from the block's shipped PNG (the same image on all six faces)."""
    path = block_texture_path(block_id)
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing; run packages/hanoi-env/scripts/make_block_textures.py")
    return CustomMaterial(
        texture=str(path.resolve()),  # a path (contains "/"): robosuite links the file as is
        tex_name=f"block{block_id}_tex",
        mat_name=f"block{block_id}_mat",
        tex_attrib={"type": "cube"},
        mat_attrib=dict(_MATERIAL_ATTRIB),
    )


def build_block(block_id: int, **box_kwargs: Any) -> BoxObject:
    """The block's robosuite :class:`BoxObject`, textured.

    ``box_kwargs`` (``density``, ``friction``, ...) go to :class:`BoxObject` unchanged;
    nothing physical is set here, so robosuite's defaults hold for anything not passed.
    The visual geom is drawn with the material; ``rgba`` is still the block's colour, so the
    object's ``rgba`` attribute names its colour.
    """
    spec = BLOCKS[block_id]
    return BoxObject(
        name=spec.name,
        size=[spec.half_size] * 3,
        rgba=list(spec.rgba),
        material=block_material(block_id),
        **box_kwargs,
    )
