"""Write the real two-view recording as a CORPUS_FORMAT demo folder (videos copied, units "cm").

    .venv/bin/python bench/real_handpose3d.py OUT_CORPUS [--demo handpose3d]

Source: ../shared/data/real/handpose3d_two_view (see tests/hands/real_corpus.py for the format).
Note: its extrinsics are documented as centimetres, but the triangulated hand is ~4.5x too small
for that (wrist to middle MCP ~2.1 cm instead of ~9 cm): the calibration unit is probably the
checkerboard square, not the centimetre.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests")]

from hands import real_corpus  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--demo", default="handpose3d")
    args = ap.parse_args()
    if not real_corpus.HANDPOSE3D.is_dir():
        sys.exit(f"{real_corpus.HANDPOSE3D} is absent")
    print(real_corpus.write_demo(args.out, args.demo))


if __name__ == "__main__":
    main()
