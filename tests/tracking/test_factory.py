"""make_tracker: kinds, options, the robust tracker loaded lazily."""

from __future__ import annotations

import pytest

from service.tracking import factory
from service.tracking.paper_tracker import PaperTracker
from service.tracking.skeleton import Skeleton


def test_paper_kind(paper19: Skeleton) -> None:
    tracker = factory.make_tracker("paper", paper19, rate_hz=120.0, init="pca")
    assert isinstance(tracker, PaperTracker)
    assert tracker.rate_hz == 120.0
    assert tracker.skeleton is paper19


def test_unknown_kind_and_option(paper19: Skeleton) -> None:
    with pytest.raises(ValueError, match=r"unknown tracker kind 'fancy'; use one of paper, robust"):
        factory.make_tracker("fancy", paper19)
    with pytest.raises(ValueError, match=r"tracker 'paper':.*'colour'"):
        factory.make_tracker("paper", paper19, colour="red")


def test_robust_is_available_or_a_clear_error(paper19: Skeleton) -> None:
    if factory.robust_available():
        assert factory.default_kind() == "robust"
        assert factory.make_tracker("robust", paper19).skeleton is paper19
    else:
        assert factory.default_kind() == "paper"
        with pytest.raises(ValueError, match="tracker 'robust' is not available"):
            factory.make_tracker("robust", paper19)


def test_missing_robust_module_is_a_value_error(
    monkeypatch: pytest.MonkeyPatch, paper19: Skeleton
) -> None:
    def boom(name: str) -> None:
        raise ImportError(f"No module named {name!r}")

    monkeypatch.setattr(factory.importlib, "import_module", boom)
    assert not factory.robust_available()
    with pytest.raises(ValueError, match="use --tracker paper"):
        factory.make_tracker("robust", paper19)
