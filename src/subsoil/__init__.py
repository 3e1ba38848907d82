"""subsoil: automatic depth control of a subsoiler used as an on-line soil compaction sensor.

The package follows the physical loop and the user's workflow: ``plant`` (the simulated machine and
field), ``sensors``, ``sim`` (closed-loop passes), ``ident`` (hitch identification), ``design``
(controller design), ``controllers`` (run-time controllers), ``hardware`` (the real-time loop),
``runlog`` (crash-safe logs), ``compaction`` (bulk density and maps) and ``report``.
"""

__version__ = "0.1.0"
