"""Cut the excerpt in tests/data/tud/ from the TUD AR.Drone 2.0 flight (tests/data/tud/README.md).

    python scripts/make_tud_excerpt.py SOURCE_DIR [--start 5] [--end 74] [--navdata-every 3] [--pose-every 3]
        [--out tests/data/tud]

SOURCE_DIR holds navdata_10_29_25.csv and optitrack_10_29_25.csv as converted from
tud-cor/ardrone2_dem_filter's matlab/getExpData10_29_25.mat (values unchanged). The excerpt keeps
the rows with start <= t_s <= end (the pose 0.5 s wider on each side, for the lag search), and of
navdata only the columns the sensor fit reads; values are copied as text, unchanged.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

NAVDATA_KEPT = ("t_s", "altd_mm", "vx_mm_s", "vy_mm_s", "rotX_deg", "rotY_deg", "rotZ_deg")
POSE_MARGIN_S = 0.5


def _cut(source: Path, target: Path, start: float, end: float, every: int, columns: tuple[str, ...] | None,
         note: str) -> int:
    with open(source, encoding="utf-8", newline="") as file:
        lines = [row for row in csv.reader(file)]
    comments = [row for row in lines if row and row[0].startswith("#")]
    body = [row for row in lines if row and not row[0].startswith("#")]
    header, rows = body[0], body[1:]
    keep = list(range(len(header))) if columns is None else [header.index(name) for name in columns]
    count = 0
    with open(target, "w", encoding="utf-8", newline="") as out:
        for row in comments:
            out.write(",".join(row) + "\n")
        out.write(f"# {note}\n")
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow([header[i] for i in keep])
        inside = [row for row in rows if start <= float(row[0]) <= end]
        for row in inside[::every]:
            writer.writerow([row[i] for i in keep])
            count += 1
    return count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", type=Path)
    parser.add_argument("--start", type=float, default=5.0)
    parser.add_argument("--end", type=float, default=74.0)
    parser.add_argument("--navdata-every", type=int, default=3, help="keep every n-th navdata row")
    parser.add_argument("--pose-every", type=int, default=3, help="keep every n-th pose row")
    parser.add_argument("--out", type=Path, default=Path("tests/data/tud"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    nav = _cut(args.source / "navdata_10_29_25.csv", args.out / "navdata_excerpt.csv", args.start, args.end,
               args.navdata_every, NAVDATA_KEPT,
               f"excerpt: t_s {args.start:g} to {args.end:g} s, every {args.navdata_every}. row; columns "
               f"{' '.join(NAVDATA_KEPT)}")
    pose = _cut(args.source / "optitrack_10_29_25.csv", args.out / "optitrack_excerpt.csv",
                args.start - POSE_MARGIN_S, args.end + POSE_MARGIN_S, args.pose_every, None,
                f"excerpt: t_s {args.start - POSE_MARGIN_S:g} to {args.end + POSE_MARGIN_S:g} s, every "
                f"{args.pose_every}. row; every column")
    print(f"{nav} navdata rows, {pose} pose rows in {args.out}")


if __name__ == "__main__":
    main()
