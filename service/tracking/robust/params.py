"""Every threshold of the robust labeler, and how it derives from rate, skeleton and noise.

Nothing here is tuned per data set. The numbers below are either costs in units of a Gaussian
negative log-likelihood (``0.5 * (error / sigma) ** 2``, so a cap of 4.5 is "3 sigma"), physical
bounds of human motion, or counts of frames/seconds that the issue fixes (3 frames to commit,
0.25 s before an occluded joint is predicted from its parent). Distances are mm, times seconds.
Everything that depends on the data (bone lengths, their spread, the prediction noise of each
joint, the frame rate) is measured online from the stream itself.
"""

from __future__ import annotations

from dataclasses import dataclass

DEFAULT_RATE_HZ = 60.0


@dataclass(frozen=True, slots=True)
class Params:
    """Costs (dimensionless), distances (mm), speeds (mm/s), times (s)."""

    unary_cap: float = 4.5  # prediction term saturates at 3 sigma: bones may overrule it
    pair_cap: float = 4.5  # a broken bone costs at most this much
    miss_cost: float = 6.0  # "not seen" costs more than one saturated term, less than two
    # ... at the start one saturated term: a joint labeled wrong there teaches the bones its
    # wrong length and stays wrong, one left out is acquired by tracking a few frames later
    # (PiG motion: both hands hidden at the start, and the arm shifted down a joint to give the
    # "hand" the pelvis marker rather than leave two joints unseen).
    start_miss_cost: float = 4.5
    dangle_cost: float = 1.5  # a bone with one end unseen: a floating ghost pays it twice
    # d log(sigma / sigma_tracked) of an occluded joint (d: the dimensions no seen neighbour's
    # bone pins, 1-3), at most 3 sigma's worth
    growth_cap: float = 4.5
    id_bonus: float = 1.5  # same DTrack id as last frame: outweighs a broken bone, not two
    chirality_cost: float = 4.5  # the torso seen mirrored (left right of right)
    direction_weight: float = 1.5  # state-free only: a bone pointing against the mean pose
    noise_mm: float = 2.0  # floor of the marker measurement noise
    accel_mm_s2: float = 50_000.0  # typical limb acceleration: prior of the prediction noise
    speed_typ_mm_s: float = 1_500.0  # growth of the uncertainty of an occluded joint
    speed_max_mm_s: float = 10_000.0  # fastest limb motion (sport): widens the gate per frame
    gate_sigmas: float = 5.0
    long_gap_s: float = 0.25  # after this, occluded joints follow their parent
    damping_s: float = 0.1  # velocity of an occluded joint decays with this time constant
    # candidate markers per joint while tracking: 5 approximates the whole problem closer than
    # 4 (20 occlusion / both rows of CMU, HDM05, PiG 99.394 -> 99.400 %, numediart 57.4 ->
    # 58.0 %, no row worse; ~4 % more CPU a frame); 6 labels as 5 does
    kmax_track: int = 5
    kmax_free: int = 7  # ... in the state-free solve
    # The start has no track to narrow the markers, and its mean pose (arms down) ranks an arm
    # held out last: more candidates per joint, and duplicates branched deeper (HDM05 starts
    # near a T-pose; with three spare markers by the chest, the wrist's own marker was not
    # among the seven best-ranked and the start took the chest's for the arm).
    kmax_start: int = 10
    start_depth: int = 10  # duplicate branching of the upright start solve (tracking: 3)
    bone_floor_rel: float = 0.07  # tolerance floor: 7 % of the length ...
    bone_floor_mm: float = 10.0  # ... + 10 mm (skin markers stretch)
    prior_range: tuple[float, float] = (0.65, 1.5)  # anthropometric length range (x reference)
    # The head body sits on the neck, not on the trunk: nodding and ducking (cervical flexion
    # ~45 degrees, about a pivot ~0.45 of a head-to-trunk link from the head marker) change the
    # distance from the head to a shoulder or pelvis marker by up to 2 sin(22.5 deg) x 0.45 of
    # it, whatever its spread while the neck was still (measured in CMU 85: down to -35 %).
    neck_flex_rel: float = 0.35
    symmetry_rel: float = 0.2  # left/right bones within 20 % ...
    symmetry_mm: float = 25.0  # ... + 25 mm
    commit_frames: int = 3  # same solution this many frames before committing / re-identifying
    reid_margin: float = 3.0  # "clearly better": by more than this much cost
    reid_same_joints: bool = False  # re-identify only by permuting markers among seen joints
    learn_window_s: float = 2.0  # memory of the online bone / noise estimates
    flexion_min_s: float = 0.5  # a limb-root bone's direction fit needs this much measurement
    lost_after_s: float = 1.0  # nothing seen this long: start over

    def learn_alpha(self, rate_hz: float) -> float:
        """EMA weight per frame for a memory of ``learn_window_s``."""
        return float(min(1.0, 1.0 / max(1.0, self.learn_window_s * rate_hz)))

    def prediction_sigma0(self, dt: float) -> float:
        """Prior std of the constant-velocity prediction error after one frame, mm."""
        return float(max(self.noise_mm, 0.5 * self.accel_mm_s2 * dt * dt))

    def gate_extra(self, dt: float) -> float:
        """How far a joint can move beyond its prediction in one frame at top speed, mm."""
        return float(self.speed_max_mm_s * dt)
