"""Frequency-domain identification of the hitch: multisine, errors-in-variables FRF, model fit."""
