"""The package version (one place; read by setuptools and written into library files)."""

__version__ = "0.1.0"
