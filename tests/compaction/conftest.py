"""Fixtures of the compaction tests.

The suite runs with ``--import-mode=importlib``, which puts no test directory on ``sys.path``; the
shared helpers module of this directory is made importable here (conftest loads before the tests).
"""

import sys
from pathlib import Path

import pytest

from subsoil.compaction.settings import load_mapping_settings

sys.path.insert(0, str(Path(__file__).resolve().parent))


@pytest.fixture(scope="session")
def mapping():
    return load_mapping_settings()
