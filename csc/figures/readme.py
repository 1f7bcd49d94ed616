"""`python -m csc.figures.readme SRC DEST`: small PNG copies of the figures for the README."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2

MAX_WIDTH_PX = 900


def shrink(src: Path, dest: Path) -> Path:
    """Copy image SRC to DEST as PNG, at most `MAX_WIDTH_PX` wide; SystemExit if unreadable."""
    image = cv2.imread(str(src), cv2.IMREAD_COLOR)
    if image is None:
        raise SystemExit(f"csc: error: {src}: not a readable image")
    if image.shape[1] > MAX_WIDTH_PX:
        scale = MAX_WIDTH_PX / image.shape[1]
        image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    dest.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(dest), image, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    return dest


def main(argv: list[str]) -> int:
    """Shrink the PNGs of folder ARGV[0] into folder ARGV[1], copy the lookup tables and the
    tuning's table and config; returns 0."""
    src, dest = Path(argv[0]), Path(argv[1])
    for png in sorted(src.glob("*.png")):
        print(shrink(png, dest / png.name))
    for table in [*sorted(src.glob("lookup_table.*")), src / "tune.md", src / "tuned.toml"]:
        if not table.is_file():
            continue
        (dest / table.name).write_bytes(table.read_bytes())
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
