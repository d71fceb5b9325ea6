"""``python -m lodw_cli`` runs the ``lodw`` command."""

from .main import cli

cli()
