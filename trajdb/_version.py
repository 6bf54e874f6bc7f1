"""The package version, in a module of its own so that low layers (``trajdb.io``) can read it
without importing the package root (which imports everything)."""

from importlib.metadata import PackageNotFoundError, version as _dist_version

try:
    __version__ = _dist_version("trajdb")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
