"""Build a tracker by kind name: the one place the service and the CLI choose a tracker.

``"paper"`` is the method of the paper (PCA / tree initialization + SOM), the baseline;
``"robust"`` is the robust tracker of ``service.tracking.robust`` (imported lazily, so the paper
tracker works while that package is absent or broken).
"""

from __future__ import annotations

import importlib
from typing import Any

from service.tracking.skeleton import Skeleton
from service.tracking.types import Tracker

KINDS = ("paper", "robust")


def robust_available() -> bool:
    """True when ``make_tracker("robust", ...)`` can work (its module imports)."""
    try:
        _robust_class()
    except ValueError:
        return False
    return True


def default_kind() -> str:
    """``"robust"`` once it exists, else ``"paper"``."""
    return "robust" if robust_available() else "paper"


def make_tracker(
    kind: str, skeleton: Skeleton, *, rate_hz: float | None = None, **options: Any
) -> Tracker:
    """A new tracker of ``kind`` ("paper" or "robust") for ``skeleton``.

    ``rate_hz`` is the nominal frame rate when known (None: from timestamps, or unknown);
    ``options`` go to the tracker's constructor. Raises ValueError for an unknown kind, an
    unavailable robust tracker, or options the tracker does not take.
    """
    if kind == "paper":
        from service.tracking.paper_tracker import PaperTracker

        cls: Any = PaperTracker
    elif kind == "robust":
        cls = _robust_class()
    else:
        raise ValueError(f"unknown tracker kind {kind!r}; use one of {', '.join(KINDS)}")
    try:
        tracker: Tracker = cls(skeleton, rate_hz=rate_hz, **options)
    except TypeError as exc:
        raise ValueError(f"tracker {kind!r}: {exc}") from None
    return tracker


def _robust_class() -> Any:
    try:
        module = importlib.import_module("service.tracking.robust.tracker")
    except ImportError as exc:
        raise ValueError(
            f"tracker 'robust' is not available ({exc}); use --tracker paper"
        ) from None
    cls = getattr(module, "RobustTracker", None)
    if cls is None:
        raise ValueError(
            "tracker 'robust' is not available (service.tracking.robust.tracker has no "
            "RobustTracker); use --tracker paper"
        )
    return cls
