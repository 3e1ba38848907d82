import os
import sqlite3

import matplotlib
import pytest
from hypothesis import settings

matplotlib.use("Agg")

# CI runs the property tests on a fixed sequence of examples (a red CI run then always means a code
# change); developers' runs keep drawing new examples and find new counterexamples.
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture
def as_version_1_log():
    """Turn a run log into what a version-1 writer made: no frame IMU columns, user_version 1."""
    def downgrade(path) -> None:
        db = sqlite3.connect(path)
        db.execute("ALTER TABLE cycles DROP COLUMN frame_pitch_rad")
        db.execute("ALTER TABLE cycles DROP COLUMN frame_heave_m")
        db.execute("PRAGMA user_version = 1")
        db.commit()
        db.close()
    return downgrade
