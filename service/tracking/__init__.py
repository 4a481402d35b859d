"""The labeling algorithms: pure numpy/scipy, no I/O, no asyncio, no pydantic.

Entry points: :func:`service.tracking.skeleton.load_skeleton` and the tracker classes, all of which
follow :class:`service.tracking.types.Tracker`.
"""

from service.jit_cache import configure as _configure_jit_cache

_configure_jit_cache()
