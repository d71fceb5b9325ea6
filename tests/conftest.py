"""Shared pytest configuration.

``LODW_FULL=1`` runs the statistical studies at full size (the issue's
figures); by default (and in CI) they run a smoke size with tolerances
widened by the smaller Monte Carlo sample.
"""

from __future__ import annotations

import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(__file__))

FULL = os.environ.get("LODW_FULL", "") == "1"


@pytest.fixture(scope="session")
def full() -> bool:
    return FULL
