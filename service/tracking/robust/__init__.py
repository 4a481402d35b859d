"""The robust labeler (issue 5): motion prediction + a global labeling of the whole skeleton.

``RobustTracker`` (in :mod:`.tracker`) is the default tracker (``make_tracker("robust", ...)``).
Modules, bottom up:

- :mod:`.topology`   skeleton arrays the kernels need (children, torso, mirror pairs)
- :mod:`.params`     every threshold, derived from the skeleton, the frame rate and measured noise
- :mod:`.bones`      bone and torso-pair lengths: anthropometric priors, learned online
- :mod:`.flexion`    limb-root bones (torso joint to elbow / knee) whose length follows the limb
- :mod:`.prediction` per-joint motion model (damped constant velocity, parent + head-frame offset)
- :mod:`.candidates` gated candidate markers per joint, with their unary costs
- :mod:`.chains`     min-sum dynamic programming over the limb chains (subtrees)
- :mod:`.torso`      the torso loop (shoulders, pelvis markers) with a chirality term; mirrored
                     twin pairs to swap back
- :mod:`.solver`     one subject's exact labeling; markers partitioned among several subjects
- :mod:`.init`       the state-free solve (self-initialization and re-identification)
- :mod:`.confidence` per-joint confidence and status; spare markers near measured joints
- :mod:`.reid`       which corrections of the tracked labeling the state-free solve proposes
- :mod:`.tracker`    the state machine that ties it together
"""

from __future__ import annotations

__all__: list[str] = []
