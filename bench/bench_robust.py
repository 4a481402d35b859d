"""Robust labeler vs the paper's SOM, side by side: accuracy, ghosts, start, confidence, speed.

Every capture in ../shared/data (random heading; native rate and 60 Hz) under the conditions of
../shared/tracking-notes.md, and every synthetic scenario of ``replay.synth``:

- ``clean``     the 16 labeled markers + head body, ids kept
- ``new-ids``   the same, marker ids new every frame
- ``occlusion`` random 0.05-0.8 s dropouts of every marker (a new id when it comes back) plus a
                2 s gap of a whole arm every 12 s (first at 3 s)
- ``ghosts``    0-3 of the capture's real spare markers (C7, CLAV, THI, HEE, ...), each visible
                ~0.3 s under one id
- ``both``      occlusion and ghosts

Every condition but ``clean`` (its ids, dropouts and ghosts are random) and every synthetic
scenario runs once per seed (``BENCH_ROBUST_SEEDS``, default 1,2,3): rates are the mean over
the seeds, "worst seed" the lowest correct fraction, times to first correct, longest wrong runs,
re-initializations and p99 the worst of them.

Metrics (the tracker is cold-started, nothing from ground truth): fraction of visible marker
labels correct over the whole sequence; fraction of ghost markers given a joint; time from the
first frame with every joint visible to the first fully correct frame ("-": never all
visible); the longest run of frames a joint's visible marker is mislabeled (from the first frame
with every visible marker right); how often a measured joint reported with confidence
>= 0.9 is wrong; per-frame time (p50 / p99) and headroom over 300 Hz (frames/s / 300).

    python -m bench robust

Filters for development (the README table is always a full run): ``BENCH_ROBUST_ONLY`` (comma
list of substrings of source names), ``BENCH_ROBUST_CONDITIONS`` (comma list, e.g.
``occlusion,both``; ``synth`` selects the scenarios), ``BENCH_ROBUST_RATES`` (``native``, ``60``),
``BENCH_ROBUST_PAPER=0`` (skip the paper baseline; its columns print ``-``),
``BENCH_ROBUST_SEEDS`` (comma list).

Frames before the capture's first head body are not scored (for every tracker alike): a subject
is a head body (issue 5), and before one exists there is nobody to label; the frame count shows
them as ``-N``. Frames where a head body drops out *after* it appeared are scored.

Joints the skeleton does not have (fingertip markers when it has no tips): their markers count
as the capture's spare markers (left out of ``clean``, ghost material under ``ghosts``), for
every tracker alike: a labeler cannot be asked to give a label its skeleton does not have.
"""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from protocol.recording import TruthFrame
from service.messages import frame_to_input
from service.tracking.factory import make_tracker
from service.tracking.skeleton import Skeleton, load_skeleton
from service.tracking.types import FrameInput

DATA = Path(__file__).resolve().parent.parent.parent / "shared" / "data"
CONDITIONS = ("clean", "new-ids", "occlusion", "ghosts", "both")
ARMS = {
    "left": ("l_elbow", "l_wrist", "l_hand", "l_tip"),
    "right": ("r_elbow", "r_wrist", "r_hand", "r_tip"),
}
MAX_SECONDS = float(os.environ.get("BENCH_ROBUST_SECONDS", "8"))


def _env_list(name: str) -> tuple[str, ...] | None:
    raw = os.environ.get(name, "").strip()
    return tuple(x.strip() for x in raw.split(",") if x.strip()) or None


ONLY = _env_list("BENCH_ROBUST_ONLY")
ONLY_CONDITIONS = _env_list("BENCH_ROBUST_CONDITIONS")
ONLY_RATES = _env_list("BENCH_ROBUST_RATES")
WITH_PAPER = os.environ.get("BENCH_ROBUST_PAPER", "1") != "0"
# Every random condition (and synthetic scenario) is run once per seed and averaged: one seed's
# occlusion pattern can hit or miss a capture's hard moment (a handspring, feet together).
SEEDS = tuple(int(x) for x in (_env_list("BENCH_ROBUST_SEEDS") or ("1", "2", "3")))


@dataclass(frozen=True, slots=True)
class Item:
    """One frame as the trackers see it, with its truth."""

    inputs: FrameInput
    truth: TruthFrame


# -- data -------------------------------------------------------------------------------------


def source_items(
    spec: str, *, rate: float | None = None, seed: int = 0, seconds: float | None = None
) -> tuple[list[Item], float]:
    """Frames of ``spec`` (``synth:NAME`` or a .c3d path, random heading) and the rate (Hz)."""
    from replay.sources import open_source

    src = open_source(spec, rate=rate, seed=seed, place="random", duration=seconds)
    out = [Item(frame_to_input(it.frame), it.truth) for it in src if it.truth is not None]
    return out, float(src.rate)


def restrict_to_skeleton(items: list[Item], skeleton: Skeleton) -> list[Item]:
    """Markers labeled with joints ``skeleton`` lacks become spare markers (truth ghosts)."""
    known = set(skeleton.joints)
    out = []
    for it in items:
        extra = [m for m, j in it.truth.labels.items() if j not in known]
        if not extra:
            out.append(it)
            continue
        labels = {m: j for m, j in it.truth.labels.items() if j in known}
        truth = replace(it.truth, labels=labels, ghosts=tuple(it.truth.ghosts) + tuple(extra))
        out.append(Item(it.inputs, truth))
    return out


def _subset(inputs: FrameInput, keep: np.ndarray, ids: np.ndarray | None = None) -> FrameInput:
    return replace(
        inputs,
        marker_ids=(inputs.marker_ids if ids is None else ids)[keep],
        markers=inputs.markers[keep],
    )


def apply_condition(items: list[Item], condition: str, rate: float, seed: int = 0) -> list[Item]:
    """``items`` (with all of a capture's spare markers as ghosts) under one bench condition."""
    rng = np.random.default_rng(seed)
    dropouts = condition in ("occlusion", "both")
    ghosts = condition in ("ghosts", "both")
    joints = sorted({j for it in items for j in it.truth.labels.values()})
    hidden = _occlusion_mask(joints, len(items), rate, rng) if dropouts else None
    episodes = _ghost_schedule(items, rate, rng) if ghosts else None
    out = []
    next_id = 1_000_000
    remap: dict[tuple[str, int], int] = {}  # (joint, episode) -> id after a dropout
    episode_of = dict.fromkeys(joints, 0)
    was_hidden = dict.fromkeys(joints, False)
    for f, it in enumerate(items):
        ids = it.inputs.marker_ids
        labels = it.truth.labels
        keep = np.zeros(ids.shape[0], np.bool_)
        new_ids = ids.copy()
        new_labels: dict[int, str] = {}
        new_ghosts: list[int] = []
        for k, mid in enumerate(ids.tolist()):
            joint = labels.get(mid)
            if joint is None:
                if episodes is not None and mid in episodes[f]:
                    keep[k] = True
                    new_ids[k] = episodes[f][mid]
                    new_ghosts.append(int(new_ids[k]))
                continue
            if hidden is not None:
                h = bool(hidden[joints.index(joint), f])
                if h:
                    was_hidden[joint] = True
                    continue
                if was_hidden[joint]:
                    was_hidden[joint] = False
                    episode_of[joint] += 1
                if episode_of[joint]:
                    key = (joint, episode_of[joint])
                    if key not in remap:
                        remap[key] = next_id
                        next_id += 1
                    new_ids[k] = remap[key]
            keep[k] = True
            new_labels[int(new_ids[k])] = joint
        if condition == "new-ids":
            perm = rng.permutation(np.flatnonzero(keep).shape[0])
            fresh = np.zeros_like(new_ids)
            fresh[keep] = 1 + perm + 1000 * (f % 1000)
            new_labels = {int(fresh[k]): labels[int(ids[k])] for k in np.flatnonzero(keep)}
            new_ids = fresh
        truth = TruthFrame(it.truth.frame, new_labels, tuple(new_ghosts), None)
        out.append(Item(_subset(it.inputs, keep, new_ids), truth))
    return out


def _occlusion_mask(joints: list[str], n: int, rate: float, rng: np.random.Generator) -> np.ndarray:
    """(len(joints), n) bool hidden: random 0.05-0.8 s dropouts + a 2 s arm gap every 12 s."""
    hidden = np.zeros((len(joints), n), np.bool_)
    for j in range(len(joints)):
        f = int(rng.exponential(3.0) * rate)
        while f < n:
            length = int(rng.uniform(0.05, 0.8) * rate)
            hidden[j, f : f + length] = True
            f += length + int(rng.exponential(3.0) * rate) + 1
    side = itertools.cycle(("left", "right"))
    start = 3.0
    while start * rate < n:
        arm = ARMS[next(side)]
        for j, name in enumerate(joints):
            if name in arm:
                hidden[j, int(start * rate) : int((start + 2.0) * rate)] = True
        start += 12.0
    return hidden


COPY_MM = 1.0  # a "marker" this close to another is a copy of it, not a second marker


def _distinct_spares(it: Item) -> list[int]:
    """The frame's spare markers, without copies of another marker.

    HDM05's three unlabeled trajectories are exact copies of LFWT, CLAV and LFHD (0.0 mm in
    every frame). Two markers cannot occupy one point, and of a marker and its copy neither is
    the "real" one: a copy of the left pelvis marker as a ghost makes that joint's label a coin
    toss for any labeler, so copies are not ghost material.
    """
    ids = it.inputs.marker_ids
    spare = np.isin(ids, np.asarray(it.truth.ghosts, np.int64))
    if not spare.any():
        return []
    x = it.inputs.markers
    d = np.linalg.norm(x[spare][:, None, :] - x[None, :, :], axis=2)
    d[np.arange(d.shape[0]), np.flatnonzero(spare)] = np.inf  # not its own copy
    # Of two copies of one spare (CLAV and *1) the first stays.
    first = np.flatnonzero(spare)[:, None] > np.arange(ids.shape[0])[None, :]
    copy = ((d < COPY_MM) & (~spare[None, :] | first)).any(axis=1)
    return [int(m) for m in ids[spare][~copy]]


def _ghost_schedule(
    items: list[Item], rate: float, rng: np.random.Generator
) -> list[dict[int, int]]:
    """Per frame: spare marker id -> ghost id, 0-3 at a time, each ~0.3 s under one id."""
    out: list[dict[int, int]] = [{} for _ in items]
    active: list[tuple[int, int, int]] = []  # (source id, ghost id, frames left)
    next_id = 2_000_000
    target = 0
    for f, it in enumerate(items):
        if f % max(1, int(0.3 * rate)) == 0:
            target = int(rng.integers(0, 4))
        spare = _distinct_spares(it)
        active = [(s, g, left - 1) for s, g, left in active if left > 1 and s in spare]
        while len(active) < target and spare:
            s = int(rng.choice(spare))
            if any(s == a for a, _, _ in active):
                break
            active.append((s, next_id, max(1, int(rng.uniform(0.2, 0.4) * rate))))
            next_id += 1
        out[f] = {s: g for s, g, _ in active}
    return out


# -- metrics ----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Score:
    frames: int
    correct: float  # fraction of visible marker labels correct
    ghosts: float  # fraction of ghost markers labeled (NaN: no ghosts)
    first_correct_s: float  # s from all-visible to the first fully correct frame (inf: never)
    longest_wrong: int  # frames
    confident_wrong: float  # fraction of confidence >= 0.9 measured joints that are wrong
    p50_ms: float
    p99_ms: float
    mean_ms: float
    reinits: int
    errors: int = 0  # frames where update() caught an exception (must be 0)
    cpu_ms: float = 0.0  # mean CPU time of this thread per frame (less sensitive to load)
    unscored: int = 0  # frames before the first head body (not scored, still timed)

    worst: float = float("nan")  # the lowest ``correct`` of the seeds combined (or itself)

    @property
    def headroom(self) -> float:
        """Frames/s on one core over 300 Hz, from the mean CPU time per frame."""
        ms = self.cpu_ms or self.mean_ms
        return 1.0 / (ms * 1e-3 * 300.0) if ms > 0 else float("inf")


def run(tracker_kind: str, skeleton: Skeleton, items: Iterable[Item], rate: float) -> Score:
    """Cold-start ``tracker_kind`` on ``items`` and score it against their truth."""
    items = list(items)
    warm = make_tracker(tracker_kind, skeleton, rate_hz=rate)
    for it in items[:10]:  # compile / cache-load kernels outside the timed loop
        warm.update(it.inputs)
    tracker = make_tracker(tracker_kind, skeleton, rate_hz=rate)
    joints = skeleton.joints
    n_ok = n_vis = n_ghost = n_ghost_lab = n_conf = n_conf_bad = 0
    times: list[float] = []
    first_visible: int | None = None
    first_correct: int | None = None
    first_ok: int | None = None
    streak: dict[str, int] = {}
    longest = 0
    reinits = 0
    errors = 0
    frames = 0
    cpu: list[float] = []
    unscored = 0
    for f, it in enumerate(items):
        c0 = time.thread_time()
        t0 = time.perf_counter()
        res = tracker.update(it.inputs)
        times.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        frames += 1
        if unscored == f and it.inputs.body_ids.shape[0] == 0:
            unscored += 1  # no head body yet: no subject to label
            continue
        reinits += res.reinitializations
        errors += "error" in res.info
        ids = it.inputs.marker_ids
        given: dict[int, tuple[str, str]] = {}
        for subj in res.subjects:
            for j, m in enumerate(subj.marker_index.tolist()):
                if m >= 0:
                    given[int(ids[m])] = (subj.subject_id, joints[j])
                    if subj.joint_confidence[j] >= 0.9 and subj.status[j] == 0:
                        n_conf += 1
                        if it.truth.labels.get(int(ids[m])) != joints[j] or not _same_subject(
                            it.truth, int(ids[m]), subj.subject_id
                        ):
                            n_conf_bad += 1
        all_ok = True
        for mid, joint in it.truth.labels.items():
            n_vis += 1
            got = given.get(mid)
            ok = got is not None and got[1] == joint and _same_subject(it.truth, mid, got[0])
            n_ok += ok
            all_ok &= ok
            key = f"{(it.truth.subjects or {}).get(mid, '')}/{joint}"
            streak[key] = 0 if ok else streak.get(key, 0) + 1
            if first_ok is not None:
                longest = max(longest, streak[key])
        for g in it.truth.ghosts:
            n_ghost += 1
            n_ghost_lab += g in given
        wanted = sum(1 for s in res.subjects) * (len(joints) - 1) if res.subjects else 0
        if first_visible is None and len(it.truth.labels) >= max(wanted, len(joints) - 2):
            first_visible = f
        if first_correct is None and first_visible is not None and all_ok and it.truth.labels:
            first_correct = f
        if first_ok is None and all_ok and it.truth.labels:
            first_ok = f  # wrong runs count from here: a start has its own metric
    t = np.array(times) * 1e3
    return Score(
        frames=frames,
        correct=n_ok / max(n_vis, 1),
        ghosts=n_ghost_lab / n_ghost if n_ghost else float("nan"),
        # NaN ("-"): every joint was never in view at once (a short capture under dropouts)
        first_correct_s=(first_correct - first_visible) / rate
        if first_correct is not None and first_visible is not None
        else (float("inf") if first_visible is not None else float("nan")),
        longest_wrong=longest,
        confident_wrong=n_conf_bad / max(n_conf, 1),
        p50_ms=float(np.percentile(t, 50)) if t.size else 0.0,
        p99_ms=float(np.percentile(t, 99)) if t.size else 0.0,
        mean_ms=float(t.mean()) if t.size else 0.0,
        cpu_ms=float(np.mean(cpu) * 1e3) if cpu else 0.0,
        reinits=reinits,
        errors=errors,
        unscored=unscored,
    )


def combine(scores: list[Score]) -> Score:
    """One row from the runs of several seeds: means of the rates, worst of the extremes."""
    if len(scores) == 1:
        return replace(scores[0], worst=scores[0].correct)
    ghosts = [x.ghosts for x in scores if not np.isnan(x.ghosts)]
    return Score(
        frames=scores[0].frames,
        correct=float(np.mean([x.correct for x in scores])),
        ghosts=float(np.mean(ghosts)) if ghosts else float("nan"),
        first_correct_s=_worst([x.first_correct_s for x in scores]),
        longest_wrong=max(x.longest_wrong for x in scores),
        confident_wrong=float(np.mean([x.confident_wrong for x in scores])),
        p50_ms=float(np.mean([x.p50_ms for x in scores])),
        p99_ms=max(x.p99_ms for x in scores),
        mean_ms=float(np.mean([x.mean_ms for x in scores])),
        reinits=max(x.reinits for x in scores),
        errors=sum(x.errors for x in scores),
        cpu_ms=float(np.mean([x.cpu_ms for x in scores])),
        unscored=scores[0].unscored,
        worst=min(x.correct for x in scores),
    )


def _worst(values: list[float]) -> float:
    """The largest of ``values`` that is a number (NaN: none is)."""
    known = [v for v in values if v == v]
    return max(known) if known else float("nan")


def _same_subject(truth: TruthFrame, mid: int, subject_id: str) -> bool:
    return truth.subjects is None or truth.subjects.get(mid) == subject_id


# -- table ------------------------------------------------------------------------------------


def _fmt(v: float, pct: bool = False) -> str:
    if v != v:  # NaN
        return "-"
    if v == float("inf"):
        return "never"
    return f"{100 * v:.1f}" if pct else f"{v:.2f}"


def rows(
    seeds: tuple[int, ...] = SEEDS, only_conditions: tuple[str, ...] | None = ONLY_CONDITIONS
) -> Iterator[tuple[str, str, str, int, Score, Score]]:
    """(source, condition, rate, frames, robust, paper) for every capture/condition/scenario:
    each random condition and scenario with ``seeds``, the conditions (and ``synth``) in
    ``only_conditions`` (None: all)."""
    from replay.synth import SCENARIOS

    s17 = load_skeleton("paper-17")
    s19 = load_skeleton("paper-19")
    conditions = [c for c in CONDITIONS if only_conditions is None or c in only_conditions]
    rates = [
        r
        for r, name in ((None, "native"), (60.0, "60"))
        if ONLY_RATES is None or name in ONLY_RATES
    ]
    for path in sorted(DATA.glob("*.c3d")):
        if ONLY is not None and not any(o in path.stem for o in ONLY):
            continue
        if not conditions:
            break
        for rate in rates:
            base, r = source_items(str(path), rate=rate, seconds=MAX_SECONDS)
            base = restrict_to_skeleton(base, s17)
            for cond in conditions:
                runs = [
                    apply_condition(base, cond, r, seed=sd)
                    for sd in (seeds[:1] if cond == "clean" else seeds)  # clean: no randomness
                ]
                yield (
                    path.stem,
                    cond,
                    f"{r:g}",
                    len(runs[0]),
                    combine([run("robust", s17, items, r) for items in runs]),
                    combine([_paper(s17, items, r) for items in runs]),
                )
    if only_conditions is not None and "synth" not in only_conditions:
        return
    for name in SCENARIOS:
        if ONLY is not None and not any(o in name for o in ONLY):
            continue
        made = [source_items(f"synth:{name}", seconds=max(MAX_SECONDS, 8.0), seed=sd)
                for sd in seeds]  # fmt: skip
        r = made[0][1]
        yield (
            name,
            "synth",
            f"{r:g}",
            len(made[0][0]),
            combine([run("robust", s19, items, r) for items, _ in made]),
            combine([_paper(s19, items, r) for items, _ in made]),
        )


def _paper(skeleton: Skeleton, items: list[Item], rate: float) -> Score:
    if WITH_PAPER:
        return run("paper", skeleton, items, rate)
    nan = float("nan")
    return Score(0, nan, nan, nan, 0, nan, 0.0, 0.0, 0.0, 0)


def main() -> None:
    print("## Robust labeler vs paper baseline (cold start, random heading)\n")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"p50 / p99 are wall-clock on a shared machine (1-min load average at start "
        f"{load:.1f} on {os.cpu_count()} cores): read them as upper bounds. CPU ms is the mean "
        f"thread CPU time per frame; headroom = 1 / (CPU ms x 300 Hz).\n"
    )
    print(
        "| source | condition | Hz | frames | correct % robust / paper | worst seed % robust "
        "| ghosts labeled % | "
        "first correct s | longest wrong (frames) | conf>=0.9 wrong % | reinit | "
        "ms/frame p50 / p99 robust | CPU ms/frame robust / paper | "
        "headroom @300 Hz (CPU) robust / paper |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    errors = 0
    for src, cond, rate, n, rb, pp in rows():
        errors += rb.errors + pp.errors
        print(
            f"| {src} | {cond} | {rate} | {n}{f' (-{rb.unscored})' if rb.unscored else ''} "
            f"| {_fmt(rb.correct, True)} / {_fmt(pp.correct, True)} | {_fmt(rb.worst, True)} "
            f"| {_fmt(rb.ghosts, True)} / {_fmt(pp.ghosts, True)} "
            f"| {_fmt(rb.first_correct_s)} / {_fmt(pp.first_correct_s)} "
            f"| {rb.longest_wrong} / {pp.longest_wrong} "
            f"| {_fmt(rb.confident_wrong, True)} / {_fmt(pp.confident_wrong, True)} | {rb.reinits} "
            f"| {rb.p50_ms:.3f} / {rb.p99_ms:.3f} | {rb.cpu_ms:.3f} / {pp.cpu_ms:.3f} "
            f"| {rb.headroom:.0f}x / {pp.headroom:.0f}x |",
            flush=True,
        )
    if errors:
        print(f"\n**{errors} frames raised inside update() (caught): a bug.**")


if __name__ == "__main__":
    main()
