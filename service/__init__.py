"""somtrack: labeled human skeletons from ART DTrack marker streams."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("somtrack")
except PackageNotFoundError:  # pragma: no cover - running from a source tree without install
    __version__ = "0.0.0"
