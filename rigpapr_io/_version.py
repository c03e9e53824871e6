"""The package version (one place; ``rigpapr_io.__version__`` re-exports it)."""

__version__ = "0.1.0"
