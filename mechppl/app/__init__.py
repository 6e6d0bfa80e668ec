"""What a command does: identify a mechanism from a log (:mod:`mechppl.app.identify`) and
identify one online, push by push (:class:`mechppl.app.identifier.Identifier`).

The layer above the studies and below the command line (``docs/architecture.md``).
"""
