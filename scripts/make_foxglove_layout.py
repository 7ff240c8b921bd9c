#!/usr/bin/env python3
"""Write config/foxglove-layout.json from autoland/record/foxglove_layout.py (tests/test_foxglove_layout.py
checks that the shipped file is what this writes).

    python scripts/make_foxglove_layout.py [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from autoland.record.foxglove_layout import foxglove_layout  # noqa: E402 - after the path is set


def layout_text() -> str:
    return json.dumps(foxglove_layout(), indent=2) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(REPO / "config" / "foxglove-layout.json"))
    args = parser.parse_args()
    Path(args.out).write_text(layout_text(), encoding="utf-8")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
