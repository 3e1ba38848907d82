"""Sub-commands of the ``subsoil`` command line, one module each (see :mod:`subsoil.cli`)."""
