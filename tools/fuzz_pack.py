"""Packs a folder into one input of riggs' folder fuzz targets (dnerf, ground_truth,
rig_folder): repeated `name NUL length(u32 LE) bytes` records, the format fuzz/src/lib.rs
unpacks. Files directly in the folder and one level of sub-folders, in name order; files over
--max-bytes are left out (seeds should be small).

    python tools/fuzz_pack.py FOLDER OUT [--max-bytes N]
"""

from __future__ import annotations

import argparse
import struct
import sys
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("folder", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--max-bytes", type=int, default=256 * 1024)
    a = ap.parse_args()
    out = bytearray()
    for p in sorted(a.folder.rglob("*")):
        rel = p.relative_to(a.folder)
        if not p.is_file() or len(rel.parts) > 2 or p.stat().st_size > a.max_bytes:
            continue
        data = p.read_bytes()
        out += str(rel.as_posix()).encode() + b"\0" + struct.pack("<I", len(data)) + data
    if not out:
        print(f"fuzz_pack: nothing to pack in {a.folder}", file=sys.stderr)
        return 1
    a.out.write_bytes(bytes(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
