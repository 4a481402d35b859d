"""The robust labeler vs the paper baseline on seeds the development never looked at.

``bench_robust`` scores every random condition with seeds 1-3, the seeds every change of the
tracker was measured on while it was developed: a change kept because it helped those draws
of dropouts and ghosts may have helped only them. This bench draws the same conditions with
other seeds (4-9 unless ``BENCH_HELDOUT_SEEDS``) on every real capture, so the table shows how
far the figures of ``bench_robust`` carry over to occlusions and ghosts the tracker was not
developed on. Same frames, scoring and trackers as ``bench_robust``; only the seeds differ.
"""

from __future__ import annotations

import os

from bench import bench_robust as br
from service.tracking.skeleton import load_skeleton

SEEDS = tuple(int(x) for x in os.environ.get("BENCH_HELDOUT_SEEDS", "4,5,6,7,8,9").split(","))
CONDITIONS = ("occlusion", "both")


def main() -> None:
    print(f"## Held-out seeds {', '.join(map(str, SEEDS))} (robust vs paper)\n")
    print(
        "The occlusion and occlusion + ghosts (*both*) conditions of the robust table "
        "(`bench robust`: first 8 s, random heading, seeds 1-3) drawn with seeds the tracker "
        "was never developed on; "
        "rates are the mean of the seeds, *worst seed* the lowest correct share.\n"
    )
    print(
        "| source | condition | Hz | correct % robust / paper | worst seed % robust / paper "
        "| ghosts labeled % robust / paper |"
    )
    print("|---|---|---|---|---|---|")
    s17 = load_skeleton("paper-17")
    fmt = br._fmt
    paths = sorted(br.DATA.glob("*.c3d"))
    if not paths:
        print(f"\n(no capture in {br.DATA}: ../shared/data is absent on this machine)")
    for path in paths:
        for rate in (None, 60.0):
            base, r = br.source_items(str(path), rate=rate, seconds=br.MAX_SECONDS)
            base = br.restrict_to_skeleton(base, s17)
            for cond in CONDITIONS:
                runs = [br.apply_condition(base, cond, r, seed=sd) for sd in SEEDS]
                rb = br.combine([br.run("robust", s17, items, r) for items in runs])
                pp = br.combine([br.run("paper", s17, items, r) for items in runs])
                print(
                    f"| {path.stem} | {cond} | {r:g} | {fmt(rb.correct, True)} / "
                    f"{fmt(pp.correct, True)} | {fmt(rb.worst, True)} / {fmt(pp.worst, True)} "
                    f"| {fmt(rb.ghosts, True)} / {fmt(pp.ghosts, True)} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
