"""The installed package's version, from its metadata (pyproject.toml)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("granjax")
except PackageNotFoundError:  # a source tree on sys.path that was never installed
    __version__ = "0+unknown"
