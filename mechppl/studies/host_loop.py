"""Moved to :mod:`mechppl.simulation.host_loop` (old name kept one release)."""

from mechppl._moved import alias

alias(__name__, "mechppl.simulation.host_loop")
