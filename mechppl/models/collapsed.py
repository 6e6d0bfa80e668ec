"""Moved to :mod:`mechppl.inference.collapsed` (old name kept one release)."""

from mechppl._moved import alias

alias(__name__, "mechppl.inference.collapsed")
