"""The robust labeler vs the paper baseline on seeds the development never looked at.

``bench_robust`` scores every random condition with seeds 1-3, the seeds every change of the
tracker was measured on while it was developed: a change kept because it helped those draws
of dropouts and ghosts may have helped only them. This bench draws the same conditions with
other seeds (10-15 unless ``BENCH_HELDOUT_SEEDS``) on every real capture, so the table shows
how far the figures of ``bench_robust`` carry over to occlusions and ghosts the tracker was not
developed on. Seeds held out are used up once a change is found by looking at them: 4-9 until
session 13, whose fold repair (``robust.folds``) came from a run of seed 5. Session 14 judged
its changes on 10-15 as well (none was found on them, six were rejected partly on them), so
the next change should be judged on seeds from 16 on. Same frames,
scoring and trackers as ``bench_robust`` (its :func:`rows`, so ``BENCH_ROBUST_ONLY`` and
``BENCH_ROBUST_RATES`` select rows here too); only the seeds differ.
"""

from __future__ import annotations

import os

from bench import bench_robust as br

SEEDS = tuple(int(x) for x in os.environ.get("BENCH_HELDOUT_SEEDS", "10,11,12,13,14,15").split(","))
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
    fmt = br._fmt
    if not any(br.DATA.glob("*.c3d")):
        print(f"\n(no capture in {br.DATA}: ../shared/data is absent on this machine)")
    for src, cond, rate, _, rb, pp in br.rows(SEEDS, CONDITIONS):
        print(
            f"| {src} | {cond} | {rate} | {fmt(rb.correct, True)} / {fmt(pp.correct, True)} "
            f"| {fmt(rb.worst, True)} / {fmt(pp.worst, True)} "
            f"| {fmt(rb.ghosts, True)} / {fmt(pp.ghosts, True)} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
