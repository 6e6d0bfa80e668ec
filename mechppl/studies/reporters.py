"""Reporters: what a study writes besides its batches, plug-ins registered by name
(:func:`register_reporter`) and chosen by a config's ``study.reporter``. The engine
(:mod:`mechppl.studies.runner`) runs the batches and builds the one dataset; a reporter
adds its variables, makes ``summary.json`` and writes its tables and figures. The generic
reporter (:data:`GENERIC`) writes the generic summary and figures; the thesis studies'
reporters live in their modules (:mod:`.thesis`, :mod:`.chapter5`, :mod:`.robot`)."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from mechppl.studies.build import BuiltStudy
from mechppl.studies.config import ConfigError, StudyConfig
from mechppl.studies.dataset import _stack, summarise
from mechppl.studies.figures import write_figures


class StudyRun(NamedTuple):
    """A finished study as a reporter sees it.

    Attributes:
        cfg, built: the config and its built study.
        results: {Batch: arrays}, each ``(M, trials of the batch, ...)`` as the loop
            recorded them (float32), with the reporter's ``fields``.
        ds: the dataset (:func:`to_dataset`, plus the reporter's variables).
        session: the bookkeeping of this session (created, batches run and resumed, ...).
    """

    cfg: StudyConfig
    built: BuiltStudy
    results: dict
    ds: object
    session: dict

    def stacked(self, field: str, runs: bool = False) -> np.ndarray:
        """(S, M, trials, ...) of one recorded field; ``runs``: (S, M * trials, ...)."""
        a = _stack(self.cfg, self.results, field)
        return a.reshape((a.shape[0], -1) + a.shape[3:]) if runs else a

    def seconds(self, strategy_index: int) -> tuple[float, float]:
        """(compile, run) wall seconds of one strategy's batches."""
        bs = [v for b, v in self.results.items() if b.strategy_index == strategy_index]
        comp = sum(float(v.get("compile_seconds", 0.0)) for v in bs)
        return comp, sum(float(v["seconds"]) for v in bs) - comp


def _generic_summary(run: StudyRun) -> dict:
    return {**summarise(run.ds, run.cfg, run.built, run.results), **run.session}


def _generic_write(out, run: StudyRun, summary: dict, figures: bool) -> list[str]:
    return write_figures(out, run.ds) if figures else []


def _generic_text(s: dict) -> str:
    lines = []
    for name, v in s["strategies"].items():
        extra = f", P(true) {v['p_true_final']:.2f}" if "p_true_final" in v else ""
        lines.append(
            f"{name}: after {s['steps']} actions P(true type) {v['p_true_type_final']:.2f}"
            f"{extra}, type errors {v['type_errors']}/{v['runs']}"
        )
    return "\n".join(lines)


@dataclass(frozen=True)
class Reporter:
    """What a study writes beside its batches, registered by name
    (:func:`register_reporter`) and chosen by the config's ``study.reporter``.

    Attributes:
        summary: ``(StudyRun) -> dict``, the JSON-ready ``summary.json``.
        write: ``(out, StudyRun, summary, figures: bool) -> [names]``: its tables and
            figures, written into ``out`` (before ``summary.json``, which is last).
        text: ``(summary) -> str``, what ``mechppl study`` prints at the end.
        dataset: ``(ds, StudyRun) -> ds``: its own variables added to ``results.nc``.
        final: ``(filt, state) -> {field: array}``: read-outs of a run's final filter
            state kept in every batch (jitted inside the loop on a kinematic world; called
            per run on the host in the host loop).
        fields: the names ``final`` returns.
        host_loop: run through the host loop (:func:`run_host_batch`) on any world.
    """

    summary: Callable = _generic_summary
    write: Callable = _generic_write
    text: Callable = _generic_text
    dataset: Callable | None = None
    final: Callable | None = None
    fields: tuple[str, ...] = ()
    host_loop: bool = False


GENERIC = Reporter()
#: reporters by name; a string value ``"module:attr"`` is imported at first use (the
#: thesis reporters live above the runner, in the modules of their studies)
REPORTERS: dict[str, Reporter | str] = {
    "thesis-3": "mechppl.studies.thesis:REPORTER",
    "thesis-5.4": "mechppl.studies.chapter5:REPORTER",
    "thesis-5.4-robot": "mechppl.studies.robot:REPORTER",
    "spatial-3d": "mechppl.studies.spatial:REPORTER",
}


def register_reporter(name: str, reporter: Reporter | str) -> None:
    """Register a reporter (or its ``"module:attr"``) under ``name`` for ``study.reporter``."""
    REPORTERS[str(name)] = reporter


def get_reporter(name: str | None) -> Reporter:
    """The reporter of ``study.reporter`` (``None``: the generic one); a name with a colon
    not registered is imported as ``"module:attr"``."""
    if name is None:
        return GENERIC
    r = REPORTERS.get(name, name if ":" in name else None)
    if r is None:
        raise ConfigError(
            f"study.reporter: unknown reporter {name!r}; registered: {', '.join(REPORTERS)}"
        )
    if isinstance(r, str):
        mod, _, attr = r.partition(":")
        try:
            r = getattr(importlib.import_module(mod), attr)
        except (ImportError, AttributeError) as err:
            raise ConfigError(f"study.reporter: cannot import {r!r}: {err}") from None
    return r
