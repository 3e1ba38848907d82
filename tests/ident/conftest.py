"""Shared fixtures: the shipped machine and small identification settings that keep tests fast."""

import dataclasses

import pytest

from subsoil.ident import load_settings
from subsoil.machine import load_machine


@pytest.fixture(scope="session")
def machine():
    return load_machine()


@pytest.fixture(scope="session")
def settings():
    return load_settings()


@pytest.fixture(scope="session")
def small(settings):
    """Factory: the shipped settings with a short period (17 s at 30 Hz), another plant or noise."""

    def make(*, n=512, kind="full", plant="hitch", periods=8, **experiment):
        exc = dataclasses.replace(settings.excitation, samples_per_period=n, kind=kind)
        ex = dataclasses.replace(settings.experiment, plant=plant, periods=periods, **experiment)
        return dataclasses.replace(settings, excitation=exc, experiment=ex)

    return make
