"""Write the blocks' face textures shipped in hanoi_env/assets/textures.

One PNG per block (``block_<id>.png``, 128x128 RGB): a disc in the block's colour on a black
face with the block's number, drawn by :func:`hanoi_env.appearance.block_face_image`.
Re-run after changing a block's colour or the face design, and commit the PNGs:

    python packages/hanoi-env/scripts/make_block_textures.py
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2

from hanoi_env.appearance import FACE_SIZE, TEXTURE_DIR, block_face_image
from hanoi_env.task import BLOCKS


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=TEXTURE_DIR)
    p.add_argument("--size", type=int, default=FACE_SIZE)
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for b in BLOCKS:
        path = args.out / f"block_{b}.png"
        rgb = block_face_image(b, args.size)
        if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9]):
            raise SystemExit(f"could not write {path}")
        print(path, f"{path.stat().st_size} bytes")


if __name__ == "__main__":
    main()
