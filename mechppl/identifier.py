"""Moved to :mod:`mechppl.app.identifier` (old name kept one release)."""

from mechppl._moved import alias

alias(__name__, "mechppl.app.identifier")
