"""Copies the ROMs of the ale-py sdist into ale_roms/, each checked against md5.json.

Usage: install_roms.py ALE_SDIST_DIR DEST_DIR
Idempotent: a ROM already present with the right MD5 is left alone.
"""
import hashlib
import json
import shutil
import sys
from pathlib import Path


def md5(path: Path) -> str:
    return hashlib.md5(path.read_bytes()).hexdigest()


def main() -> int:
    sdist, dest = Path(sys.argv[1]), Path(sys.argv[2])
    roms = sdist / "src" / "ale" / "python" / "roms"
    table = json.loads((roms / "md5.json").read_text())
    dest.mkdir(parents=True, exist_ok=True)
    installed = 0
    for name, digest in sorted(table.items()):
        src = roms / name
        if not src.is_file():
            print(f"setup: error: {src} listed in md5.json is missing", file=sys.stderr)
            return 1
        if md5(src) != digest:
            print(f"setup: error: {src} has the wrong MD5 (expected {digest})", file=sys.stderr)
            return 1
        target = dest / name
        if not (target.is_file() and md5(target) == digest):
            tmp = target.with_suffix(".tmp")
            shutil.copyfile(src, tmp)
            tmp.replace(target)
            installed += 1
    shutil.copyfile(roms / "md5.json", dest / "md5.json")
    print(f"setup: {len(table)} ROMs verified in {dest} ({installed} newly installed)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
