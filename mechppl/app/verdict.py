"""The verdict of an identification: what a model-quality check says of a type, and the
plain sentence — "identified", "leading: … — not yet identified: …" or "no hypothesis
explains the log" — from the type posterior, its interval, the checks and the flags
(:func:`verdict_of`, the rule of ``mechppl identify`` and ``Identifier.summary``).
"""

from __future__ import annotations

import math

import numpy as np

from mechppl.analysis.pit_tests import (  # noqa: F401  (the rule's tests, re-exported)
    check_p,
    chi2_lower_p,
    pit_bias_p,
    pit_sign_p,
    pit_tail_p,
)

#: The model-quality check's level: a check p-value (:func:`check_p`, the Bonferroni of its
#: three one-sided PIT tests) below it makes the type a misfit (:func:`assess`), so on logs
#: from the type the verdict's nominal false-alarm rate is at most ALPHA; measured per type
#: in docs/logs.md, "The model-quality verdict, calibrated". Also the χ² lower-tail level
#: of "overdispersed".
ALPHA = 0.01
#: "identified" only when the leading type's posterior interval lies above this
IDENTIFIED_LEVEL = 0.95


def _fmt_p(p: float) -> str:
    return f"{p:.2g}" if p >= 1e-3 else f"{p:.1e}"


def check_note(name: str, c) -> str:
    """One checked type's line: χ² on its dof with its upper-tail p-value (a description:
    not a test of the rule), and the p-values of the rule's three PIT tests."""
    return (
        f"{name}: χ² = {c.chi2:.1f} on {c.dof} dof (p = {_fmt_p(c.p_value)}), PIT tails "
        f"p = {_fmt_p(pit_tail_p(c))}, bias p = {_fmt_p(pit_bias_p(c))}, sign p = "
        f"{_fmt_p(pit_sign_p(c))}"
    )


def reading(p_tails: float, p_bias: float, p_sign: float, p_lower: float) -> str:
    """The rule of :func:`assess` on the four p-values: ``"misfit"`` when
    :func:`check_p` < :data:`ALPHA`, else ``"overdispersed"`` when the χ² lower-tail
    ``p_lower`` < ALPHA, else ``"fits"``."""
    if check_p(p_tails, p_bias, p_sign) < ALPHA:
        return "misfit"
    return "overdispersed" if float(p_lower) < ALPHA else "fits"


def assess(check) -> str:
    """Read a ``ModelCheck``: ``"fits"``, ``"misfit"`` or ``"overdispersed"``.

    * ``"misfit"`` — the observations fall further into the predictive's tails than it
      allows (:func:`pit_tail_p`) or on one side of it (:func:`pit_bias_p` by the PIT's
      mean, :func:`pit_sign_p` by its signs): the check's p-value, the three tests'
      Bonferroni (:func:`check_p`), below :data:`ALPHA`. The type does not explain the
      log;
    * ``"overdispersed"`` — not a misfit, and χ² lower-tail p < ALPHA: the predictive is
      *wider* than the data (the filter's noise exceeds the world's, e.g. the ch. 5
      filter's σ_trans 0.10 m against a world's 0–0.025 m): conservative, not wrong;
    * ``"fits"`` — neither.

    The tests read the PIT values, whose law under the model (uniform) does not depend on
    the predictive's shape, and all are one-sided against a predictive too narrow or off
    centre: a predictive wider than the data piles the PIT in the middle, which the old
    two-sided KS test rejected (false alarms on up to 100 % of the logs of correct models
    in the worlds where the ch. 5 filter's noise is conservative). The χ² of the
    Gaussian-standardised residuals is reported, not tested: its upper tail depends on the
    predictive being Gaussian, which it is not for a door or a latch at σ_trans 0.10 m
    (docs/logs.md, "The model-quality verdict, calibrated", for both measurements).
    """
    return reading(pit_tail_p(check), pit_bias_p(check), pit_sign_p(check), chi2_lower_p(check))


def check_passes(check) -> bool:
    """Whether a ``ModelCheck`` *passes*: it is not a misfit (:func:`assess`). An
    overdispersed check passes — a predictive wider than the data is not evidence against
    the type."""
    return assess(check) != "misfit"


def _logit(p: float) -> float:
    p = min(max(float(p), 1e-300), 1 - 1e-16)
    return math.log(p) - math.log1p(-p)


def pushes_suggested(p: float, n_steps: int, level: float = IDENTIFIED_LEVEL) -> int | None:
    """About how many more pushes bring the leading type's posterior ``p`` to ``level``,
    extrapolating its log-odds linearly in the pushes (log-odds of a right type grow
    about linearly with the data); ``None`` when the log-odds are not yet in its favour
    (p ≤ 1/2) or there are no pushes. A rough guide, not a guarantee."""
    if n_steps < 1 or p <= 0.5:
        return None
    if p >= level:
        return 0
    return max(1, math.ceil(n_steps * _logit(level) / _logit(p)) - n_steps)


def verdict_of(
    names,
    tpost,
    lo,
    hi,
    order,
    checks,
    n_unexplained,
    diagnosis,
    *,
    unreliable=None,
    level: float = 0.9,
    n_steps: int = 0,
) -> tuple[bool, bool, str]:
    """The plain verdict: ``(explained, identified, sentence)``.

    * "no hypothesis explains the log: …" — the filter counted observations no hypothesis
      explains, or every checked type fails the model-quality check;
    * "identified: X (p, interval) …" — only when the interval's lower bound clears
      :data:`IDENTIFIED_LEVEL` (0.95), X's model-quality check ran and passes
      (:func:`check_passes`: not a misfit by :func:`assess`), and no type's evidence is
      flagged unreliable;
    * otherwise "leading: X (p, interval) — not yet identified: <why>", with the remedy:
      N more pushes (:func:`pushes_suggested`) when p is below the level, more particles or
      replicates when only the error bars are too wide or an evidence is unreliable.
    """
    best = names[order[0]]
    b = order[0]
    pct = f"{100 * level:g}%"
    pb = f"p = {tpost[b]:.3g}, {pct} interval [{lo[b]:.3f}, {hi[b]:.3f}]"
    if n_unexplained > 0:
        return False, False, f"no hypothesis explains the log: {diagnosis}"
    reading = {n: assess(c) for n, c in checks.items()}
    failed = [n for n in checks if reading[n] == "misfit"]
    if checks and len(failed) == len(checks):
        which = "the one checked type" if len(checks) == 1 else f"all {len(checks)} leading types"
        verb = "fails" if len(checks) == 1 else "fail"
        return (
            False,
            False,
            (
                f"no hypothesis explains the log: {which} {verb} the model-quality check "
                f"({'; '.join(check_note(n, checks[n]) for n in failed)}; p < {ALPHA}); the "
                "posterior only ranks wrong models — check the units, the noise setting "
                "(--sigma-obs, --sigma-trans) or add a mechanism type"
            ),
        )
    flagged = [] if unreliable is None else [names[k] for k in np.flatnonzero(unreliable)]
    why = []
    if lo[b] < IDENTIFIED_LEVEL:
        n_more = pushes_suggested(float(tpost[b]), n_steps)
        if tpost[b] >= IDENTIFIED_LEVEL:
            why.append(
                f"the interval's lower bound {lo[b]:.3f} is below {IDENTIFIED_LEVEL:g}: the "
                "error bars are too wide — more particles (--particles) or replicates "
                "(--replicates) suggested"
            )
        elif n_more is None:
            why.append(
                f"p is below {IDENTIFIED_LEVEL:g} and the log does not yet favour {best}: "
                "more pushes suggested"
            )
        else:
            why.append(
                f"the interval's lower bound {lo[b]:.3f} is below {IDENTIFIED_LEVEL:g}: "
                f"about {n_more} more pushes suggested"
            )
    if flagged:
        why.append(
            f"the evidence of {', '.join(flagged)} is unreliable (the weights collapsed): "
            "more particles (--particles) suggested"
        )
    if not checks:
        why.append("no model-quality check run (--check-top)")
    elif best in failed:
        ok = [n for n in checks if n not in failed]
        why.append(
            f"{best} fails the model-quality check ({check_note(best, checks[best])}) while "
            f"{', '.join(ok)} pass(es)"
        )
    elif best not in checks:
        why.append(f"{best}'s model-quality check not run (--check-top)")
    if why:
        return True, False, f"leading: {best} ({pb}) — not yet identified: {'; '.join(why)}"
    note = check_note(best, checks[best])
    if reading[best] == "overdispersed":
        note += "; the predictive is wider than the data: the filter's noise is conservative"
    return (
        True,
        True,
        (f"identified: {best} ({pb}); it explains the log (model-quality check {note})"),
    )


__all__ = [
    "ALPHA",
    "IDENTIFIED_LEVEL",
    "assess",
    "check_note",
    "check_p",
    "check_passes",
    "chi2_lower_p",
    "pit_bias_p",
    "pit_sign_p",
    "pit_tail_p",
    "pushes_suggested",
    "reading",
    "verdict_of",
]
