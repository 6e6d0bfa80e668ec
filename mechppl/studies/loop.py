"""Moved to :mod:`mechppl.simulation.loop` (old name kept one release)."""

from mechppl._moved import alias

alias(__name__, "mechppl.simulation.loop")
