"""Limb-root bone lengths: one learned length vs the direction fit of ``flexion.py``, side by side.

For every capture in ../shared/data (native rate, the whole recording, the labeled markers and
the head body), each bone from a torso joint to an elbow or knee is fitted, as the tracker fits
it (``learn_flexion``, ``flexion_coefficients``), on the frames of the first three quarters where
both its ends are in view; the last quarter is predicted. "learned" is the mean length over the
fitted frames (what one learned length can do at best), "fit" the length the direction fit gives
for the bone's measured direction in the trunk frame of that frame's torso markers. Rms and worst
error in mm over the held-out frames, and their range of lengths.

    python -m bench flexion
"""

from __future__ import annotations

import numpy as np

from bench.bench_robust import DATA, restrict_to_skeleton, source_items
from service.tracking.robust.flexion import (
    FlexionModel,
    flexion_coefficients,
    learn_flexion,
    limb_root_bones,
    trunk_frame,
)
from service.tracking.robust.init import yaw_frame
from service.tracking.robust.topology import build_topology
from service.tracking.skeleton import load_skeleton

FIT_SHARE = 0.75


def _bone_rows(path: str) -> list[tuple[str, int, float, float, float, float, float, float]]:
    skel = load_skeleton("paper-17")
    topo = build_topology(skel)
    roots = limb_root_bones(topo.parents, topo.torso)
    items, _ = source_items(path)
    items = [it for it in restrict_to_skeleton(items, skel) if it.inputs.body_ids.shape[0]]
    nj = topo.n_joints
    model = FlexionModel.empty(roots)
    split = int(FIT_SHARE * len(items))
    held: list[list[tuple[float, float]]] = [[] for _ in roots]
    fitted_len: list[list[float]] = [[] for _ in roots]
    agree = np.ones(nj, np.bool_)
    for f, it in enumerate(items):
        index = {name: k for k, name in enumerate(skel.joints)}
        midx = np.full(nj, -1, np.int64)
        for k, mid in enumerate(it.inputs.marker_ids.tolist()):
            name = it.truth.labels.get(int(mid))
            if name in index:
                midx[index[name]] = k
        markers = np.asarray(it.inputs.markers, dtype=np.float64)
        head = it.inputs.body_positions[0]
        fallback = yaw_frame(it.inputs.body_rotations[0], skel.head_axes)
        if f < split:
            learn_flexion(midx, markers, agree, head, topo.parents, topo.torso, topo.chir_left,
                          topo.chir_right, fallback, roots, model.xtx, model.xty,
                          model.yty)  # fmt: skip
            for i, j in enumerate(roots.tolist()):
                q = topo.parents[j]
                if midx[j] >= 0 and midx[q] >= 0:
                    fitted_len[i].append(float(np.linalg.norm(markers[midx[j]] - markers[midx[q]])))
            continue
        if f == split:
            coef = flexion_coefficients(model.xtx, model.xty, model.yty, 1.0)
        pos = np.zeros((nj, 3))
        use = midx >= 0
        pos[use] = markers[midx[use]]
        frame = trunk_frame(head, pos, use, topo.torso, topo.chir_left, topo.chir_right, fallback)
        for i, j in enumerate(roots.tolist()):
            q = topo.parents[j]
            if midx[j] < 0 or midx[q] < 0 or not np.isfinite(coef[i, 0]):
                continue
            d = markers[midx[j]] - markers[midx[q]]
            n = float(np.linalg.norm(d))
            u = frame.T @ (d / n)
            held[i].append((n, float(np.sqrt(max(coef[i, 0] + coef[i, 1:4] @ u, 0.0)))))
    out = []
    for i, j in enumerate(roots.tolist()):
        if not held[i] or not fitted_len[i]:
            continue
        true, fit = np.array(held[i]).T
        learned = float(np.mean(fitted_len[i]))
        e_l, e_f = learned - true, fit - true
        out.append((skel.joints[j], len(true), float(true.min()), float(true.max()),
                    float(np.sqrt(np.mean(e_l**2))), float(np.sqrt(np.mean(e_f**2))),
                    float(np.abs(e_l).max()), float(np.abs(e_f).max())))  # fmt: skip
    return out


def main() -> None:
    print("## Limb-root bone lengths: one learned length vs the direction fit (held-out quarter)\n")
    paths = sorted(DATA.glob("*.c3d"))
    if not paths:
        print(f"(no captures in {DATA}: nothing to measure)")
        return
    print("| capture | bone | held-out frames | length range mm | rms learned / fit mm "
          "| worst learned / fit mm |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for path in paths:
        for name, n, lo, hi, rl, rf, wl, wf in _bone_rows(str(path)):
            print(f"| {path.stem} | {name} | {n} | {lo:.0f}-{hi:.0f} | {rl:.1f} / {rf:.1f} "
                  f"| {wl:.0f} / {wf:.0f} |")  # fmt: skip
