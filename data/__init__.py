"""The shipped default LODW library (``default.h5``, built from ``default.toml``); see README.md."""
