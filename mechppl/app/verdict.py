"""The verdict of an identification: what a model-quality check says of a type, and the
plain sentence — "identified", "leading: … — not yet identified: …" or "no hypothesis
explains the log" — from the type posterior, its interval, the checks and the flags
(:func:`verdict_of`, the rule of ``mechppl identify`` and ``Identifier.summary``).
"""

from __future__ import annotations

import math

import numpy as np

#: A check's p-value below this flags the type (as ``predictive_check``'s default).
ALPHA = 0.01
#: "identified" only when the leading type's posterior interval lies above this
IDENTIFIED_LEVEL = 0.95


def _fmt_p(p: float) -> str:
    return f"{p:.2g}" if p >= 1e-3 else f"{p:.1e}"


def check_note(name: str, c) -> str:
    """One checked type's line: χ² on its dof with its p-value, and the PIT's p-value."""
    return (
        f"{name}: χ² = {c.chi2:.1f} on {c.dof} dof (p = {_fmt_p(c.p_value)}), "
        f"PIT p = {_fmt_p(c.pit_p_value)}"
    )


def assess(check) -> str:
    """Read a ``ModelCheck``: ``"fits"``, ``"misfit"`` or ``"overdispersed"``.

    * ``"misfit"`` — the residuals are larger than the model's predictive allows (χ²
      upper-tail p < :data:`ALPHA`), or the PIT values are not uniform (KS p < ALPHA)
      while χ² is not small: the type does not explain the log;
    * ``"overdispersed"`` — χ² lower-tail p < ALPHA: the predictive is *wider* than the
      data (the filter's noise exceeds the world's, e.g. the ch. 5 filter's σ_trans
      0.10 m against a world's 0.025 m). The PIT then piles up in the middle and its KS
      test rejects too, but the type is not contradicted by the log: conservative, not
      wrong;
    * ``"fits"`` — neither.
    """
    from scipy import stats  # lazy: scipy.stats costs the CLI's start about a second

    if check.p_value < ALPHA:
        return "misfit"
    if float(stats.chi2.cdf(check.chi2, check.dof)) < ALPHA:
        return "overdispersed"
    return "misfit" if check.pit_p_value < ALPHA else "fits"


def check_passes(check) -> bool:
    """Whether a ``ModelCheck`` *passes*: neither its χ² upper-tail p nor its PIT's KS p is
    below :data:`ALPHA` (``ModelCheck.flagged``). An overdispersed check whose PIT is
    uniform passes (the ch. 5 filter's conservative noise on a door); one whose PIT is not
    (a sinusoid through the free body: χ² = 0.8 on 64 dof, PIT p = 4.3e-12) does not: the
    check then cannot say the type explains the log, so nothing is claimed — the type is
    not a misfit either (it is not "no hypothesis explains")."""
    return not (check.p_value < ALPHA or check.pit_p_value < ALPHA)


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
      (:func:`check_passes`: neither p-value below :data:`ALPHA`), and no type's evidence
      is flagged unreliable;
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
    elif not check_passes(checks[best]):
        why.append(
            f"{best}'s model-quality check does not pass ({check_note(best, checks[best])}; "
            f"p < {ALPHA}): the predictive is far wider than the data and the PIT is not "
            "uniform, so the check cannot confirm that it explains the log — check the "
            "noise setting (--sigma-trans, --sigma-obs)"
        )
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
    "check_passes",
    "pushes_suggested",
    "verdict_of",
]
