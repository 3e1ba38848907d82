"""Fixtures of the compaction tests."""

import pytest

from subsoil.compaction.settings import load_mapping_settings


@pytest.fixture(scope="session")
def mapping():
    return load_mapping_settings()
