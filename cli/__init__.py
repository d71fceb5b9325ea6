"""The ``lodw`` command-line tool (installed as the package ``lodw_cli``)."""
