"""Run-time controllers (what runs on the tractor) and their common interface.

Named ``controllers`` rather than ``control``, which is python-control's import name.
"""
