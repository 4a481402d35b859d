"""The paper's section 6 on our data: PCA init, tree init, SOM tracking, speed.

    python -m bench paper

Sources: synthetic subjects (``replay.synth``) and the real captures in ../shared/data/
(converted with ``replay.c3d`` at 60 Hz, random heading and place, as ``somtrack convert`` does).
Real-capture rows are skipped with a note when ../shared/data is absent.

The paper's captures had exactly the skeleton's markers; ours have the capture's other markers
too (C7, CLAV, UPA, FRM, WRB, THI, SHN, HEE, ...). Rows marked "paper markers" drop those, as
the paper's setup; rows marked "+ distractors" keep them.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from replay.stream import Take
from service.evaluation import LabelScore, labels_from_result
from service.tracking.anthropometry import SegmentLengths, with_tolerances
from service.tracking.init import reference_lengths, reference_widths
from service.tracking.paper_tracker import PaperTracker
from service.tracking.pca_init import PcaInitializer
from service.tracking.skeleton import Skeleton, load_skeleton
from service.tracking.tree_init import WIDTH_PAIRS, TreeInitializer, with_width_tolerances
from service.tracking.types import FrameInput

DATA = Path(__file__).resolve().parent.parent.parent / "shared" / "data"
REAL = ("cmu_85_02", "cmu_85_12", "hdm05_bd_05-01_01", "btk_pig_motion_flatfoot_full")
SYNTH_POSES = ("walk", "reach", "wave", "crouch", "device", "stand-up", "turn", "arm-raise")
RATE = 60.0


# -- data -----------------------------------------------------------------------------------
def synth_take(scenario: str, seed: int, duration: float) -> Take:
    from replay.synth import generate

    return generate(scenario, duration=duration, rate=RATE, seed=seed, place="random")


def real_take(name: str, seed: int, *, distractors: bool) -> Take | None:
    path = DATA / f"{name}.c3d"
    if not path.is_file():
        return None
    from replay.c3d import c3d_take, pick_map, read_c3d

    data = read_c3d(path)
    map_ = pick_map(data.labels, str(path))
    if not distractors:
        map_ = dataclasses.replace(map_, extras=(), fragments=False)
    return c3d_take(data, map_, rate=RATE, place="random", seed=seed)


def frame_of(
    take: Take, k: int, sk: Skeleton, rng: np.random.Generator
) -> tuple[FrameInput, dict[int, str], list[int], NDArray[np.int64]]:
    """Frame k of a Take as tracker input with shuffled marker order, plus its truth.

    Returns (input, labels marker id -> joint, ghost ids, (J,) true marker row per joint).
    """
    markers = take.markers[k]
    labels = take.labels
    visible = np.flatnonzero(np.all(np.isfinite(markers), axis=1))
    order = visible[rng.permutation(len(visible))]
    ids = order.astype(np.int64)  # the slot is the marker id
    pos = take.body_positions[k]
    rot = take.body_rotations[k]
    body_ok = np.all(np.isfinite(pos), axis=1)
    bids = np.asarray(take.body_ids, np.int64)[body_ok]
    frame = FrameInput(k, k / RATE, ids, markers[order], bids, pos[body_ok], rot[body_ok])
    truth = {int(s): labels[s] for s in order if labels[s] in sk.joints}
    ghosts = [int(s) for s in order if labels[s] not in sk.joints]
    rows = np.full(sk.n_joints, -1, np.int64)
    for row, s in enumerate(order):
        if labels[s] in sk.joints:
            rows[sk.index(labels[s])] = row
    return frame, truth, ghosts, rows


def measured_lengths(take: Take, sk: Skeleton) -> SegmentLengths:
    """The subject's own segment lengths (median over the take): a tape measure's answer."""
    labels = take.labels
    slot = {lab: i for i, lab in enumerate(labels) if lab is not None}
    head = take.body_positions[:, 0]
    out = []
    for p, c in sk.segments:
        a = head if p == sk.head else take.markers[:, slot[sk.joints[p]]]
        b = take.markers[:, slot[sk.joints[c]]]
        out.append(float(np.nanmedian(np.linalg.norm(a - b, axis=1))))
    return with_tolerances(sk, np.array(out))


def measured_widths(take: Take, sk: Skeleton) -> dict[tuple[str, str], tuple[float, float]]:
    """The subject's shoulder and pelvic widths (median marker distances), as a tape measure."""
    slot = {lab: i for i, lab in enumerate(take.labels) if lab is not None}
    widths = {}
    for a, b in WIDTH_PAIRS:
        if a in slot and b in slot:
            d = np.linalg.norm(take.markers[:, slot[a]] - take.markers[:, slot[b]], axis=1)
            widths[(a, b)] = float(np.nanmedian(d))
    return with_width_tolerances(widths)


def sampled_frames(take: Take, n: int, rng: np.random.Generator) -> Iterator[int]:
    """n random frames where the head and every joint marker are visible."""
    markers = take.markers
    ok = np.all(np.isfinite(take.body_positions[:, 0]), axis=1)
    joint_slots = [i for i, lab in enumerate(take.labels) if lab is not None]
    ok &= np.all(np.isfinite(markers[:, joint_slots, 0]), axis=1)
    pool = np.flatnonzero(ok)
    yield from rng.choice(pool, size=min(n, len(pool)), replace=False).tolist()


def pct(a: float, b: float) -> str:
    return f"{100 * a / b:.0f} %" if b else "n/a"


# -- 6.1 PCA ----------------------------------------------------------------------------------
def bench_pca() -> None:
    print("### PCA alignment (paper 6.1: 100 % for T-poses with all markers)\n")
    print("| poses | skeleton | headings | labeled completely |")
    print("|---|---|---|---|")
    sk19, sk17 = load_skeleton("paper-19"), load_skeleton("paper-17")
    rng = np.random.default_rng(0)
    ok = 0
    n = 200
    for seed in range(n):
        take = synth_take("tpose", seed, 2 / RATE)
        frame, _, _, rows = frame_of(take, 0, sk19, rng)
        pca = PcaInitializer(sk19).fit(
            frame.markers, frame.body_positions[0], frame.body_rotations[0]
        )
        ok += pca.marker_index_.tolist() == rows.tolist()
    print(f"| synthetic T-pose (random subject, heading, place) | paper-19 | {n} | {pct(ok, n)} |")
    for name, first in (("hdm05_bd_05-01_01", 0),):
        ok = total = 0
        for seed in range(100):
            real = real_take(name, seed, distractors=False)
            if real is None:
                break
            frame, _, _, rows = frame_of(real, first, sk17, rng)
            pca = PcaInitializer(sk17).fit(
                frame.markers, frame.body_positions[0], frame.body_rotations[0]
            )
            ok += pca.marker_index_.tolist() == rows.tolist()
            total += 1
        if total:
            print(
                f"| {name} frame 0 (near T-pose), paper markers | paper-17 | {total} | "
                f"{pct(ok, total)} |"
            )
    print()


# -- 6.2 tree ---------------------------------------------------------------------------------
Widths = dict[tuple[str, str], tuple[float, float]]
TreeItem = tuple[FrameInput, NDArray[np.int64], SegmentLengths, SegmentLengths, Widths, Widths]


def _tree_rate(
    items: list[TreeItem],
    sk: Skeleton,
    tree_ms: list[float] | None = None,
) -> dict[str, str]:
    res: dict[str, str] = {}
    for lengths_kind in ("measured", "estimated"):
        for constraints in (False, True):
            ok = 0
            nodes = []
            for frame, rows, measured, estimated, m_widths, e_widths in items:
                lengths = measured if lengths_kind == "measured" else estimated
                widths = m_widths if lengths_kind == "measured" else e_widths
                t0 = time.perf_counter()
                tree = TreeInitializer(sk, lengths, constraints=constraints, widths=widths).fit(
                    frame.markers, frame.body_positions[0], frame.body_rotations[0]
                )
                if tree_ms is not None and constraints and lengths_kind == "measured":
                    tree_ms.append((time.perf_counter() - t0) * 1e3)
                ok += tree.marker_index_.tolist() == rows.tolist()
                nodes.append(tree.nodes_expanded_)
            key = f"{lengths_kind}/{'with' if constraints else 'without'}"
            res[key] = pct(ok, len(items))
            res[key + "/nodes"] = f"{np.median(nodes):.0f}"
    return res


def bench_tree(tree_ms: list[float]) -> None:
    print("### Tree-based initialization (paper 6.2: 80 %, 100 % with additional constraints)\n")
    print(
        "Fully correct frames (every joint's marker right). *measured*: the subject's own "
        "segment lengths (median over the capture, as a tape measure would give); *estimated*: "
        "from the head body's height with standard ratios (no measurements). *without* = best "
        "leaf per chain, absolute mm costs, chains checked only for their side (the paper's "
        "tree); *with* = the additional constraints (one marker per chain by branch and "
        "bound, left/right from the head, per-tolerance costs, shoulder and pelvic widths, "
        "joint flexion limits, toe forward and below the ankle as a soft cue). Nodes = median "
        "nodes expanded per frame.\n"
    )
    print(
        "| poses | frames | measured, without | measured, with | estimated, without | "
        "estimated, with | nodes (with) |"
    )
    print("|---|---|---|---|---|---|---|")
    sk19, sk17 = load_skeleton("paper-19"), load_skeleton("paper-17")
    rng = np.random.default_rng(1)
    groups: list[tuple[str, Skeleton, list[Take]]] = []
    synth = [synth_take(sc, seed, 12.0) for seed, sc in enumerate(SYNTH_POSES)]
    groups.append(("synthetic (8 motions)", sk19, synth))
    for distractors in (False, True):
        maybe = [real_take(name, 7, distractors=distractors) for name in REAL]
        takes = [t for t in maybe if t is not None]
        if len(takes) < len(maybe):
            print("| real captures | skipped: ../shared/data absent | | | | | |")
            break
        label = "real (4 captures), " + ("+ distractors" if distractors else "paper markers")
        groups.append((label, sk17, takes))
    for label, sk, takes in groups:
        items: list[TreeItem] = []
        per = (40 if "distractors" in label else 150) // len(takes) + 1
        for take in takes:
            measured = measured_lengths(take, sk)
            m_widths = measured_widths(take, sk)
            for k in sampled_frames(take, per, rng):
                frame, _, _, rows = frame_of(take, k, sk, rng)
                estimated = reference_lengths(sk, None, frame.body_positions[0])
                e_widths = reference_widths(None, frame.body_positions[0])
                items.append((frame, rows, measured, estimated, m_widths, e_widths))
        r = _tree_rate(items, sk, tree_ms if "paper markers" in label else None)
        print(
            f"| {label} | {len(items)} | {r['measured/without']} | {r['measured/with']} | "
            f"{r['estimated/without']} | {r['estimated/with']} | "
            f"{r['measured/with/nodes']} / {r['estimated/with/nodes']} |"
        )
    print()


# -- 6.3 SOM ----------------------------------------------------------------------------------
def _track(
    take: Take, sk: Skeleton, *, hide: NDArray[np.bool_] | None = None, seed: int = 0
) -> tuple[LabelScore, list[LabelScore], list[float], dict[str, int]]:
    """Cold-start tracking of a whole take; hide (T, M) marks extra marker slots to drop."""
    tracker = PaperTracker(sk, rate_hz=RATE)
    score = LabelScore(sk.joints)
    thirds = [LabelScore(sk.joints) for _ in range(3)]
    rng = np.random.default_rng(seed)
    times: list[float] = []
    inits: dict[str, int] = {}
    markers = take.markers
    if hide is not None:
        markers = markers.copy()
        markers[hide] = np.nan
        take = dataclasses.replace(take, markers=markers)
    for k in range(len(markers)):
        frame, truth, ghosts, _ = frame_of(take, k, sk, rng)
        t0 = time.perf_counter()
        result = tracker.update(frame)
        times.append(time.perf_counter() - t0)
        for key, method in result.info.items():
            if key.startswith("init:") and result.subjects[0].state.name == "TRACKING":
                inits[str(method)] = inits.get(str(method), 0) + 1
        predicted = labels_from_result(frame.marker_ids, result, sk.joints)
        score.add(predicted, truth, ghosts)
        thirds[min(3 * k // len(markers), 2)].add(predicted, truth, ghosts)
    return score, thirds, times, inits


def _one_marker_hidden(take: Take, joint: str, start: float, seconds: float) -> NDArray[np.bool_]:
    labels = take.labels
    hide = np.zeros(take.markers.shape[:2], bool)
    a, b = round(start * RATE), round((start + seconds) * RATE)
    hide[a:b, labels.index(joint)] = True
    return hide


def _arm_hidden(take: Take, side: str, start: float, seconds: float) -> NDArray[np.bool_]:
    labels = take.labels
    hide = np.zeros(take.markers.shape[:2], bool)
    a, b = round(start * RATE), round((start + seconds) * RATE)
    for part in ("shoulder", "elbow", "wrist", "hand", "tip"):
        if f"{side}_{part}" in labels:
            hide[a:b, labels.index(f"{side}_{part}")] = True
    return hide


def bench_som(all_times: list[float]) -> None:
    print(
        '### SOM tracking (paper 6.3: "performed very well" with one marker occluded; '
        "loses track in the 2 s full-arm occlusion)\n"
    )
    print(
        "Cold start (auto init, nothing from the truth), epsilon 0.5 / others 0.05, sigma 100 mm, "
        "4 "
        "iterations, 60 Hz. Labels correct = fraction of marker labels right; the window "
        "columns split the take in thirds, to show errors cascading.\n"
    )
    print(
        "| data | condition | frames | init | labels correct | fully correct frames | "
        "1st / 2nd / 3rd third | ghosts labeled |"
    )
    print("|---|---|---|---|---|---|---|---|")
    sk19, sk17 = load_skeleton("paper-19"), load_skeleton("paper-17")
    rows: list[tuple[str, str, Take | None, Skeleton, NDArray[np.bool_] | None]] = []
    for scenario in ("tpose", "walk", "reach"):
        take = synth_take(scenario, 3, 20.0)
        rows.append((f"synth:{scenario}", "clean", take, sk19, None))
    walk = synth_take("reach", 3, 20.0)
    rows.append(
        (
            "synth:reach",
            "l_wrist hidden 5 s (from 4 s)",
            walk,
            sk19,
            _one_marker_hidden(walk, "l_wrist", 4.0, 5.0),
        )
    )
    rows.append(
        (
            "synth:arm-occlusion",
            "2 s arm gaps every 12 s",
            synth_take("arm-occlusion", 3, 20.0),
            sk19,
            None,
        )
    )
    rows.append(
        (
            "synth:dropouts",
            "walk, 0.05-0.5 s dropouts of every marker",
            synth_take("dropouts", 3, 20.0),
            sk19,
            None,
        )
    )
    rows.append(
        ("synth:ghosts", "walk, 0-3 ghosts a frame", synth_take("ghosts", 3, 20.0), sk19, None)
    )
    rolling = real_take("numediart_03_rolling", 5, distractors=False)
    rows.append(
        (
            "numediart_03_rolling",
            "real gaps (23 % missing), rolling on the floor",
            rolling,
            sk19,
            None,
        )
    )
    for name in REAL:
        real = real_take(name, 5, distractors=False)
        if real is None:
            rows.append((name, "skipped: ../shared/data absent", None, sk17, None))
            continue
        take = real
        dur = len(take.t) / RATE
        rows.append((name, "clean, paper markers", take, sk17, None))
        rows.append(
            (
                name,
                "l_wrist hidden 3 s",
                take,
                sk17,
                _one_marker_hidden(take, "l_wrist", min(2.0, dur / 4), 3.0),
            )
        )
        rows.append(
            (
                name,
                "left arm hidden 2 s",
                take,
                sk17,
                _arm_hidden(take, "l", min(2.0, dur / 4), 2.0),
            )
        )
    hdm = real_take("hdm05_bd_05-01_01", 5, distractors=True)
    if hdm is not None:
        rows.append(("hdm05_bd_05-01_01", "clean + distractors", hdm, sk17, None))
    for data, cond, maybe_take, sk, hide in rows:
        if maybe_take is None:
            print(f"| {data} | {cond} | | | | | | |")
            continue
        take = maybe_take
        score, score_thirds, times, inits = _track(take, sk, hide=hide)
        all_times.extend(times)
        s = score.summary()
        thirds = " / ".join(_p(t.summary().labels_correct) for t in score_thirds)
        init = ", ".join(f"{k} x{v}" for k, v in sorted(inits.items())) or "none"
        print(
            f"| {data} | {cond} | {s.frames} | {init} | {_p(s.labels_correct)} | "
            f"{_p(s.frames_fully_correct)} | {thirds} | {_p(s.ghosts_labeled)} |"
        )
    print()


def _p(v: float | None) -> str:
    return "n/a" if v is None else f"{100 * v:.1f} %"


def bench_speed(tree_ms: list[float]) -> None:
    print("### Per-frame time (one core)\n")
    print(
        "Tracking frames of synth:walk (30 s, 18 markers, one subject) after a warm-up; "
        "initialization = one tree fit of the tree benchmark above (paper markers).\n"
    )
    print(
        "Wall clock and, in brackets, this thread's CPU time (immune to other processes on a "
        "shared machine).\n"
    )
    print("| what | backend | frames | p50 | p99 | frames/s at p50 | headroom over 300 Hz (p99) |")
    print("|---|---|---|---|---|---|---|")
    sk = load_skeleton("paper-19")
    take = synth_take("walk", 11, 30.0)
    rng = np.random.default_rng(0)
    frames = [frame_of(take, k, sk, rng)[0] for k in range(len(take.t))]
    for backend in ("numba", "numpy"):
        tracker = PaperTracker(sk, rate_hz=RATE)
        tracker.update(frames[0])
        for f in frames[1:30]:  # warm-up (numba loads its cached kernel on first use)
            tracker.update(f)
        for subject in tracker._subjects.values():
            assert subject.som is not None
            subject.som.backend = backend
        wall, cpu = [], []
        for f in frames[30:]:
            t0, c0 = time.perf_counter(), time.thread_time()
            tracker.update(f)
            wall.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c0)
        w, c = np.array(wall) * 1e3, np.array(cpu) * 1e3
        w50, w99 = np.percentile(w, 50), np.percentile(w, 99)
        c50, c99 = np.percentile(c, 50), np.percentile(c, 99)
        print(
            f"| SOM tracking | {backend} | {len(w)} | {w50:.3f} ({c50:.3f}) ms | "
            f"{w99:.3f} ({c99:.3f}) ms | {1e3 / w50:.0f} | "
            f"{(1e3 / 300) / w99:.1f}x ({(1e3 / 300) / c99:.1f}x) |"
        )
    t = np.array(tree_ms)
    p50, p99 = np.percentile(t, 50), np.percentile(t, 99)
    print(
        f"| tree initialization | numpy | {len(t)} | {p50:.1f} ms | {p99:.1f} ms | "
        f"{1e3 / p50:.0f} | {(1e3 / 300) / p99:.2f}x |"
    )
    print()


def main() -> None:
    t0 = time.perf_counter()
    bench_pca()
    tree_ms: list[float] = []
    bench_tree(tree_ms)
    bench_som([])
    bench_speed(tree_ms)
    print(f"(paper bench: {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
