"""``mechppl identify LOG`` and ``mechppl simulate --log`` (issue #12 item 4).

The default suite runs one small real identification (a simulated door, a two-type bank
of 100 particles, 2 replicates, the model check of the leading type) and refuses bad input
(Hypothesis-fuzzed logs) with exit code 2 and one line before any work. Slow: the chunked
runner against ``ParticleBank.run_replicates`` and the scanned model check against
``filter_predictive_check`` (one-type bank), and the six-type and exact-filter round trips.
"""

import contextlib
import io
import json
import os
from pathlib import Path

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from mechppl.app.identify import identify, make_filter, run_log, sampled_check
from mechppl.cli import main
from mechppl.inference import ParticleBank
from mechppl.logs import COLUMNS, RobotLog, parse_csv, read_log

# the bootstrap bank: make_filter's default, so identify() calls below share its compiles
SMALL = ["--types", "free,revolute", "--particles", "100", "--replicates", "2"]
# at 100 particles the flag's default minimum (20 particles, docs/smc.md "Evidence audit")
# fires on every run — the bootstrap's ESS at the chapter-5 noise is about 1 % of n — so
# these tests of the verdict's plumbing keep the floor at 1 % of 100 = 1 particle
SMALL += ["--proposal", "bootstrap", "--min-ess", "0"]
#: make_filter's options for the same bank (shared compiles)
SMALL_FILTER = {"types": ("free", "revolute"), "n_particles": 100, "reliable_min_ess": 0}
TARGETS = "0.12,0;0.06,0;0.12,0;0.12,-0.12;0.06,-0.06;0.12,-0.12;0,-0.12;0,-0.06"


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def door(tmp_path_factory):
    """A simulated Table 3.3 door's log, identified once through the CLI."""
    d = tmp_path_factory.mktemp("identify")
    log = d / "door.csv"
    rc, out, err = _run(
        [
            "simulate",
            "table-3.3/revolute-1",
            "--targets",
            TARGETS,
            "--noise",
            "thesis-ch5",
            "--log",
            str(log),
        ]
    )
    assert rc == 0, err
    rc, out, err = _run(
        [
            "identify",
            str(log),
            *SMALL,
            "--check-top",
            "1",
            "--seed",
            "1",
            "--json",
            str(d / "r.json"),
            "--plot",
            str(d / "r.png"),
        ]
    )
    assert rc == 0, err
    return {"dir": d, "log": log, "out": out, "json": json.loads((d / "r.json").read_text())}


def test_simulate_log_is_the_simulation(door):
    log = read_log(door["log"])
    assert log.n_steps == 8 and log.times is None
    assert door["log"].read_text().startswith("# mechppl simulate table-3.3/revolute-1")
    from mechppl.models import World, get_instance, get_noise

    world = World(get_instance("table-3.3/revolute-1"), noise=get_noise("thesis-ch5").world)
    run = world.run(jax.random.PRNGKey(0), log.targets)  # simulate's default seed 0
    assert np.array_equal(log.observations, np.asarray(run.observations, dtype=float))


def test_identify_finds_the_door(door):
    r = door["json"]
    assert r["best"] == "revolute" and r["types"] == ["free", "revolute"]
    p = r["posterior"]["revolute"]
    assert p["p"] > 0.95 and p["lo"] <= p["p"] + 1e-6 and p["hi"] >= p["p"] - 1e-6
    assert sum(v["p"] for v in r["posterior"].values()) == pytest.approx(1.0, abs=1e-5)
    assert r["filter"] == {**r["filter"], "kind": "particle", "replicates": 2, "seed": 1}
    assert list(r["checks"]) == ["revolute"] and r["checks"]["revolute"]["dof"] == 16
    assert r["explained"] and r["n_unexplained"] == 0
    assert r["verdict"].startswith("identified: revolute")
    est = r["estimates"][0]
    assert est["type"] == "revolute" and set(est["map"]["theta"]) == {"r", "alpha0"}
    assert set(est["summary"]) == {"r", "alpha0"}
    assert "identified: revolute" in door["out"] and "wrote" in door["out"]
    assert (door["dir"] / "r.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_identify_json_to_stdout_and_quiet(door):
    rc, out, err = _run(
        ["identify", str(door["log"]), *SMALL, "--check-top", "0", "--json", "--no-plot"]
    )
    assert rc == 0 and json.loads(out)["best"] == "revolute" and json.loads(out)["checks"] == {}
    rc, out, _ = _run(
        ["identify", str(door["log"]), *SMALL, "--check-top", "1", "--seed", "1", "--quiet"]
        + ["--no-plot"]
    )
    assert rc == 0 and out.count("\n") == 1 and out.startswith("identified: revolute")
    # without the model-quality check nothing is claimed (the check must pass)
    rc, out, _ = _run(
        ["identify", str(door["log"]), *SMALL, "--check-top", "0", "--quiet", "--no-plot"]
    )
    assert rc == 0 and out.count("\n") == 1 and out.startswith("leading: revolute (p = ")
    assert "not yet identified:" in out and "no model-quality check run" in out


def test_no_hypothesis_explains_a_log_far_from_every_type(door):
    """Pushes after the first land 1 m away: no type reaches there; the verdict says so."""
    log = read_log(door["log"])
    ob = log.observations.copy()
    ob[1:] = 1.0
    filt = make_filter("particle", **SMALL_FILTER)
    with pytest.warns(UserWarning, match="no hypothesis explains"):
        ident = identify(
            RobotLog(log.targets, ob, None, "far.csv"), filt, replicates=2, check_top=0
        )
    assert not ident.explained and ident.n_unexplained == 7
    assert ident.verdict.startswith("no hypothesis explains the log: no hypothesis explains")


# ----------------------------------------------------- what a user reads (the report)
def _door_ident(door, seed=1, **kw):
    """identify() on the fixture's log with the fixture's filter (its compiles reused)."""
    filt = make_filter("particle", **SMALL_FILTER)
    return identify(read_log(door["log"]), filt, replicates=2, seed=seed, **kw)


def test_unreliable_flag_reaches_text_and_json(door, monkeypatch):
    """A type whose replicates collapsed is marked in the table, the JSON and the verdict.

    The flag is the bank's (``ParticleBank.unreliable``; when it fires is its business):
    stubbed here to fire for ``free`` in one replicate, so the test is of the plumbing
    only — before, ``identify`` passed a plain array and the mark never appeared."""
    from mechppl.app.identify import format_report, identify_figure, to_json

    def flag(self, state):
        out = np.zeros(np.shape(state.t) + (len(self.types),), bool)
        out[..., 0] = True  # free, in every replicate
        return out

    monkeypatch.setattr(ParticleBank, "unreliable", flag)
    ident = _door_ident(door, check_top=1)
    text = format_report(ident)
    free_row = next(ln for ln in ident.table.splitlines() if ln.startswith("free"))
    assert free_row.endswith("[unreliable]") and "note: unreliable — free" in text
    js = to_json(ident)
    assert js["posterior"]["free"]["unreliable"] is True
    assert js["posterior"]["revolute"]["unreliable"] is False and js["unreliable"] == ["free"]
    # an unreliable competitor blocks the claim, whatever p says
    assert not ident.identified and js["identified"] is False
    assert ident.verdict.startswith("leading: revolute") and "free is unreliable" in ident.verdict
    labels = [t.get_text() for t in identify_figure(ident).findobj(_Text)]
    assert any("[unreliable]" in t for t in labels)


def _collapse_free_in_replicate_0(run, ess):
    """``run`` with replicate 0's free cloud collapsed: its smallest reweighting ESS set to
    ``ess`` particles (what ``BankState`` records after a collapse). Nothing else moves."""
    import jax.numpy as jnp

    st = run.states
    free = st.types[0]
    m = np.array(free.min_ess)
    m[0] = ess
    types = (free._replace(min_ess=jnp.asarray(m, free.min_ess.dtype)),) + tuple(st.types[1:])
    return run._replace(states=st._replace(types=types))


def test_collapsed_replicate_in_the_batched_state_is_marked(door, monkeypatch):
    """The flag unstubbed, in the default suite: the real run's batched state with one
    replicate's free cloud collapsed. ``ParticleBank.unreliable`` reads it and the table,
    the note, the JSON (per type) and the figure say so, and nothing is claimed. Before,
    ``identify`` handed ``evidence_from_replicates`` a plain array of log Ẑ: no mark."""
    import mechppl.inference.run as mr
    from mechppl.app.identify import format_report, identify_figure, to_json

    real = mr.run_log
    ess = {"v": 1.0}
    monkeypatch.setattr(
        mr, "run_log", lambda *a, **kw: _collapse_free_in_replicate_0(real(*a, **kw), ess["v"])
    )
    ident = _door_ident(door, check_top=1)
    # the threshold is 1 % of 100 = 1 particle (SMALL_FILTER's minimum 0), strict
    assert ident.filt.type_floors()[0] == pytest.approx(1.0)
    assert list(ident.unreliable) == [False, False]
    ess["v"] = 0.5  # below it: the weights on about one particle
    ident = _door_ident(door, check_top=1)
    assert list(ident.unreliable) == [True, False]
    text = format_report(ident)
    rows = {ln.split()[0]: ln for ln in ident.table.splitlines() if ln.split()}
    assert rows["free"].endswith("[unreliable]") and "[unreliable]" not in rows["revolute"]
    assert "note: unreliable — free" in text
    js = to_json(ident)
    assert js["posterior"]["free"]["unreliable"] is True and js["unreliable"] == ["free"]
    assert js["posterior"]["revolute"]["unreliable"] is False
    assert not ident.identified and js["identified"] is False
    assert "the evidence of free is unreliable" in ident.verdict
    labels = [t.get_text() for t in identify_figure(ident).findobj(_Text)]
    assert any("[unreliable]" in t for t in labels)


def test_a_sinusoid_log_is_not_identified(door, monkeypatch):
    """A hand moving along a sine (32 pushes, each target twice the step ahead: the hand
    stops half way): the free body leads with p = 1, its check is overdispersed (χ² = 0.8
    on 64 dof) with its x PIT values on one side of 1/2 (29 of 32 below: sign test
    p = 3.8e-4) — a misfit by the one-sided rule of issue #24 item 3, so "no hypothesis
    explains the log". Before: "identified: free (p = 1); it explains the log" (issue #25
    item 8), then (the two-sided KS test, PIT p = 4.3e-12, read as "does not pass")
    "leading: free … not yet identified". Chunks of 8 steps: the door's compiled shapes."""
    import functools

    import mechppl.analysis.model_quality as mq
    import mechppl.inference.run as mr

    monkeypatch.setattr(mr, "run_log", functools.partial(mr.run_log, chunk=8))
    monkeypatch.setattr(mq, "sampled_check", functools.partial(mq.sampled_check, chunk=8))
    s = np.arange(1, 33)
    ob = np.stack([0.01 * s, 0.05 * np.sin(s / 5)], 1)
    prev = np.vstack([[0.0, 0.0], ob[:-1]])
    filt = make_filter("particle", **SMALL_FILTER)
    ident = identify(
        RobotLog(prev + 2 * (ob - prev), ob, None, "sinusoid"),
        filt,
        replicates=2,
        seed=1,
        check_top=1,
    )
    c = ident.checks["free"]
    assert ident.posterior[0] > 0.999 and c.pit_p_value < 1e-6 and c.chi2 < 0.1 * c.dof
    assert not ident.explained and not ident.identified
    assert ident.verdict.startswith("no hypothesis explains the log: the one checked type")
    assert "sign p = 3.8e-04" in ident.verdict


@pytest.mark.slow  # a one-row log: chunks of one step, a compile of its own
def test_one_row_revolute_log_keeps_its_map_inside_its_hdi(door):
    """A one-row revolute log (issue #25 item 8: MAP α₀ = −2.475 outside the reported
    HDI [+0.70, +4.03]; p = 0.236 called "identified"): every MAP inside its HDI, and
    nothing claimed at p < 0.95."""
    log = read_log(door["log"])
    one = RobotLog(log.targets[:1], log.observations[:1], None, "one-row")
    filt = make_filter("particle", **SMALL_FILTER)
    ident = identify(one, filt, replicates=2, seed=1, check_top=1)
    rev = next(e for e in ident.estimates if e.type == "revolute")
    a = rev.summary["alpha0"]
    assert a["hdi_lo"] <= a["map"] == rev.map.params["alpha0"] <= a["hdi_hi"]
    assert a["period"] == pytest.approx(2 * np.pi)
    for e in ident.estimates:
        for pname, v in e.summary.items():
            assert v["hdi_lo"] <= v["map"] <= v["hdi_hi"], (e.type, pname)
    assert ident.posterior.max() < 0.95 and not ident.identified
    assert ident.verdict.startswith("leading: ")


def _Text(a):  # noqa: N802 - a findobj predicate
    from matplotlib.text import Text

    return isinstance(a, Text)


def test_figure_shows_the_reports_verdict_and_one_colour_per_type(door):
    from mechppl.app.identify import check_lines, format_report, identify_figure, type_color

    ident = _door_ident(door, check_top=1)
    report = format_report(ident).splitlines()
    fig = identify_figure(ident)
    texts = {t.get_gid(): t.get_text() for t in fig.findobj(_Text) if t.get_gid()}
    assert texts["verdict"] == ident.verdict == report[-1]
    assert ident.verdict.startswith("identified: revolute")
    for line in check_lines(ident):
        assert line in texts["check"] and f"  {line}" in report
    # one colour per type: the locus panel's and the posterior panel's lines agree
    axes = fig.axes
    col = type_color(ident, "revolute")
    locus = [ln for ln in axes[1].get_lines() if ln.get_label() == "revolute: locus"]
    trace = [ln for ln in axes[-1].get_lines() if ln.get_label() == "revolute"]
    assert locus and trace and locus[0].get_color() == trace[0].get_color() == col
    # the posterior panel is the pooled posterior: it ends at the reported value
    assert trace[0].get_ydata()[-1] == pytest.approx(ident.posterior[1], abs=1e-9)
    # units on every parameter, α0 in rad and degrees, and the pivot drawn
    title = axes[1].get_title()
    assert "r = " in title and " m" in title and "rad (" in title and "°" in title
    assert any(ln.get_label().startswith("pivot (") for ln in axes[1].get_lines())
    assert "alpha0 [rad]" in "\n".join(report) and "r [m]" in "\n".join(report)


@pytest.mark.slow  # a bootstrap bank of its own (one more compile)
def test_collapsed_replicates_are_marked_unreliable_unstubbed(door):
    """No stub: a poorly fitting type (prismatic on the door's log) with a bootstrap bank
    of 500 particles collapses (reweighting ESS below max(1 % of n, 20) = 20 particles) in some
    replicate; the report marks it and the JSON says so per type."""
    rc, out, err = _run(
        ["identify", str(door["log"]), "--types", "free,prismatic", "--particles", "500"]
        + ["--replicates", "4", "--proposal", "bootstrap", "--check-top", "0", "--no-plot"]
    )
    assert rc == 0, err
    rc, js, err = _run(
        ["identify", str(door["log"]), "--types", "free,prismatic", "--particles", "500"]
        + ["--replicates", "4", "--proposal", "bootstrap", "--check-top", "0", "--json"]
        + ["--no-plot"]
    )
    r = json.loads(js)
    flagged = [t for t, v in r["posterior"].items() if v["unreliable"]]
    assert flagged and r["unreliable"] == flagged and not r["identified"]
    for t in flagged:
        assert any(ln.startswith(t) and ln.endswith("[unreliable]") for ln in out.splitlines())
    assert "note: unreliable — " in out and "is unreliable" in r["verdict"]


@pytest.mark.parametrize(
    "instance",
    [
        "table-3.3/revolute-1",
        "table-3.3/prismatic-1",
        # free leads there: its check is one more compile (about 12 s)
        pytest.param("table-3.3/latch-2-1", marks=pytest.mark.slow),
    ],
)
def test_every_report_keeps_its_points_inside_its_intervals(door, instance):
    """Logs of the door's length from three instances, through the fixture's filter (its
    compiles reused): in each report every type's pooled p lies in its interval, every
    MAP in its HDI, and "identified" appears exactly when the lower bound clears 0.95 and
    the check passes."""
    from mechppl.app.identify import IDENTIFIED_LEVEL, check_passes, format_report
    from mechppl.models import World, get_instance, get_noise

    log = read_log(door["log"])
    world = World(get_instance(instance), noise=get_noise("thesis-ch5").world)
    ob = np.asarray(world.run(jax.random.PRNGKey(3), log.targets).observations, dtype=float)
    ident = _door_ident({"log": _write_log(door["dir"], instance, log.targets, ob)}, check_top=1)
    assert np.all(ident.posterior_lo - 1e-12 <= ident.posterior)
    assert np.all(ident.posterior <= ident.posterior_hi + 1e-12)
    for e in ident.estimates:
        for pname, v in e.summary.items():
            assert v["hdi_lo"] <= v["map"] == e.map.params[pname] <= v["hdi_hi"], pname
    b = int(np.argmax(ident.posterior))
    best = ident.types[b]
    claim = bool(
        ident.posterior_lo[b] >= IDENTIFIED_LEVEL
        and check_passes(ident.checks[best])
        and not ident.unreliable.any()
        and ident.n_unexplained == 0
    )
    assert ident.identified is claim
    assert format_report(ident).splitlines()[-1].startswith("identified:") is claim


def _write_log(d, name, tg, ob) -> Path:
    from mechppl.logs import write_log

    path = Path(d) / (name.replace("/", "_") + ".csv")
    write_log(path, RobotLog(tg, ob, None, name))
    return path


class _Stop(Exception):
    pass


def test_cli_bank_options_and_their_measured_default(door, monkeypatch):
    """--proposal / --rejuvenation reach the bank; the default is the measured one
    (docs/logs.md: adapted, no rejuvenation); no run (identify is stubbed)."""
    import mechppl.app.identify as mi
    import mechppl.cli.identify as ci

    seen = []

    def grab(log, filt, **kw):
        seen.append(filt)
        raise _Stop

    monkeypatch.setattr(ci, "identify", grab)
    log = str(door["log"])
    for extra, want in [
        ([], (mi.DEFAULT_PROPOSAL, mi.DEFAULT_REJUVENATION, 16)),
        (["--proposal", "bootstrap", "--rejuvenation", "mh"], ("bootstrap", "mh", 16)),
        (["--rejuvenation", "jitter"], ("adapted", "jitter", 16)),
    ]:
        with pytest.raises(_Stop):
            main(["identify", log, "--types", "free,revolute", "--no-plot", *extra])
        f = seen[-1]
        assert (f.proposal, f.rejuvenation, f.history) == want
    assert (mi.DEFAULT_PROPOSAL, mi.DEFAULT_REJUVENATION) == ("adapted", None)
    rc, _, err = _run(["identify", log, "--filter", "grid", "--proposal", "adapted"])
    assert rc == 2 and "--proposal needs --filter particle" in err


@pytest.fixture(scope="module")
def drawer_x():
    """A drawer along x (φ = 0 ≡ π): a one-type prismatic bank identifies it."""
    from mechppl.models import Mechanism, World, get_noise, get_type

    mech = Mechanism(get_type("prismatic"), (0.0,))
    tg = np.array([[0.12, 0.0], [0.06, 0.0], [0.12, 0.02], [-0.06, 0.0], [0.12, -0.02]] * 2)
    ob = np.asarray(
        World(mech, noise=get_noise("thesis-ch5").world).run(jax.random.key(4), tg).observations
    )
    filt = make_filter("particle", types=("prismatic",), n_particles=400)
    ident = identify(RobotLog(tg, ob, None, "drawer-x"), filt, replicates=2, check_top=0)
    return filt, ident, tg, ob


def test_axis_along_x_is_averaged_on_its_circle(drawer_x):
    """φ has period π (an axis): particles near 0 and near π are one axis. Before, the
    bank's and identify's means used 2π and landed near π/2 (84° off on a slide cabinet)."""
    filt, ident, tg, ob = drawer_x
    e = ident.estimates[0]
    s = e.summary["phi"]
    assert s["period"] == pytest.approx(np.pi) and s["unit"] == "rad"
    assert e.map.params["phi"] == s["map"]
    assert abs(np.degrees(s["mean"] - s["map"])) < 1.0, s  # in the MAP's branch
    assert s["hdi_lo"] <= s["map"] <= s["hdi_hi"] and s["hdi_hi"] - s["hdi_lo"] < 0.2
    # the axis itself is x: within a degree of 0 modulo π
    assert abs(np.degrees((s["map"] + np.pi / 2) % np.pi - np.pi / 2)) < 3.0
    # the bank's own posterior mean, per replicate, agrees with that replicate's MAP axis
    from mechppl.app.identify import run_log

    run = run_log(filt, jax.random.split(jax.random.PRNGKey(ident.seed))[0], tg, ob, 2)
    for r in range(2):
        st = jax.tree_util.tree_map(lambda a, r=r: a[r], run.states)
        mean = filt.posterior_mean(st, "prismatic").params["phi"]
        w = np.asarray(st.types[0].log_w)
        phi_map = float(np.asarray(st.types[0].theta)[int(np.argmax(w)), 0])
        assert abs(np.degrees(mean - phi_map)) < 1.0, (r, mean, phi_map)
    # the ArviZ export reads the draws in the pooled MAP's branch, so their weighted
    # linear mean (what ArviZ's summaries take) is the circular one (raw draws: no
    # resampling compile)
    from mechppl.inference.evidence import to_inference_data

    idata = to_inference_data(filt, run.states, resample=False)
    da = idata.posterior["prismatic.phi"]
    assert da.attrs["period"] == pytest.approx(np.pi)
    m0 = float(np.mean(da.attrs["branch"]))
    assert np.all(np.abs(da.values - m0) <= np.pi / 2 + 1e-9)
    lz = np.asarray(run.states.types[0].log_z, dtype=float)
    lw = idata.sample_stats["log_weight.prismatic"].values + (lz - lz.max())[:, None]
    w = np.exp(lw) / np.exp(lw).sum()
    assert abs(np.degrees(float(np.sum(w * da.values)) - s["map"])) < 1.0


def test_axis_under_a_user_prior_uses_its_period(drawer_x):
    """A user prior on φ over (−π, π) — a full turn, where the default is [0, π): the axis
    still has period π. The drawer's particles are put in that support by moving every
    other one by −π (the same axis), so the cloud sits near −π, 0 and +π: averaged with
    period 2π (the prior's width; before, the helper fell back to 2π whatever the prior)
    the mean lands about π/2 away. Bank mean and ArviZ export in the MAP's branch, within
    a degree of the MAP. No run: the states are the fixture's."""
    import dataclasses

    import jax.numpy as jnp
    import numpyro.distributions as dist

    from mechppl.inference.evidence import to_inference_data

    filt, ident, tg, ob = drawer_x
    user = dataclasses.replace(
        filt, priors=(dist.Uniform(jnp.array([-np.pi]), jnp.array([np.pi])).to_event(1),)
    )
    run = run_log(filt, jax.random.split(jax.random.PRNGKey(ident.seed))[0], tg, ob, 2)
    tp = run.states.types[0]
    th = np.array(tp.theta)
    th[:, 1::2, 0] -= np.pi  # (R, n, 1): every other particle to the other end
    moved = run.states._replace(types=(tp._replace(theta=jnp.asarray(th, tp.theta.dtype)),))
    spread = np.ptp(th[..., 0])
    assert spread > 5.0  # the cloud straddles the full turn
    for r in range(2):
        st = jax.tree_util.tree_map(lambda a, r=r: a[r], moved)
        mean = user.posterior_mean(st, "prismatic").params["phi"]
        w = np.asarray(st.types[0].log_w)
        phi_map = float(np.asarray(st.types[0].theta)[int(np.argmax(w)), 0])
        assert abs(np.degrees(mean - phi_map)) < 1.0, (r, mean, phi_map)
    idata = to_inference_data(user, moved, resample=False)
    da = idata.posterior["prismatic.phi"]
    assert da.attrs["period"] == pytest.approx(np.pi)
    lz = np.asarray(moved.types[0].log_z, dtype=float)
    lw = idata.sample_stats["log_weight.prismatic"].values + (lz - lz.max())[:, None]
    w = np.exp(lw) / np.exp(lw).sum()
    m = float(np.sum(w * da.values))
    assert (
        abs(
            np.degrees(((m - ident.estimates[0].map.params["phi"]) + np.pi / 2) % np.pi - np.pi / 2)
        )
        < 1.0
    )


def test_figure_of_a_drawer_shows_its_axis_units_and_the_verdict(drawer_x):
    """The prismatic panel: the axis drawn (its angle mod 180°), φ with its unit in rad
    and degrees, the title's p and interval the report's, and the verdict on top the
    report's last line (no check run: no check text, nothing claimed)."""
    from mechppl.app.identify import format_report, identify_figure, type_color

    ident = drawer_x[1]
    fig = identify_figure(ident)
    texts = {t.get_gid(): t.get_text() for t in fig.findobj(_Text) if t.get_gid()}
    assert texts["verdict"] == ident.verdict == format_report(ident).splitlines()[-1]
    assert "check" not in texts and ident.verdict.startswith("leading: prismatic")
    ax = fig.axes[1]
    phi = ident.estimates[0].map.params["phi"]
    axis = [ln for ln in ax.get_lines() if ln.get_label().startswith("axis ")]
    assert axis and axis[0].get_color() == type_color(ident, "prismatic")
    assert axis[0].get_label() == f"axis {np.degrees(phi):.1f}° (mod 180°)"
    title = ax.get_title()
    assert f"phi = {phi:.3g} rad ({np.degrees(phi):.1f}°)" in title
    lo, hi = ident.posterior_lo[0], ident.posterior_hi[0]
    assert f"p = {ident.posterior[0]:.3g} [{lo:.3f}, {hi:.3f}]" in title


def test_one_row_posterior_keeps_its_map_inside_its_hdi(door, monkeypatch):
    """A one-row revolute log's posterior, cheaply: the door's rows 2–8 skipped (the state
    kept, the compiled shapes of the door's run), no check. Issue #25 item 8: MAP
    α₀ = −2.475 outside the reported HDI [+0.70, +4.03]; main on this run (seed 2): MAP
    α₀ = −2.474 outside HDI [+0.904, +3.809] and "identified: revolute (p = 0.519)".
    Every MAP inside its HDI, α₀ on its circle (2π), and nothing claimed."""
    import functools

    import mechppl.inference.run as mr

    monkeypatch.setattr(mr, "run_log", functools.partial(mr.run_log, skip=range(1, 8)))
    ident = _door_ident(door, seed=2, check_top=0)
    assert np.all(ident.trace[1:] == ident.trace[1])  # one row's posterior, then kept
    rev = next(e for e in ident.estimates if e.type == "revolute")
    a = rev.summary["alpha0"]
    assert a["period"] == pytest.approx(2 * np.pi) and a["hdi_hi"] - a["hdi_lo"] > 1.0
    assert a["map"] < -2.0  # -2.537 rad here: the branch where main's MAP fell outside
    for e in ident.estimates:
        for pname, v in e.summary.items():
            assert v["hdi_lo"] <= v["map"] == e.map.params[pname] <= v["hdi_hi"], (e.type, pname)
    assert not ident.identified and ident.verdict.startswith("leading: ")


@pytest.fixture(scope="module")
def tiny():
    """A one-type bank (free body: random transitions, cheap to compile) and a log."""
    bank = ParticleBank(types=("free",), n_particles=16)
    rng = np.random.default_rng(3)
    tg = rng.uniform(-0.12, 0.12, (5, 2))
    ob = tg + rng.normal(0, 0.03, (5, 2))
    return bank, tg, ob


@pytest.mark.slow  # a one-type bank's compiles (the door test covers both paths)
def test_run_log_is_run_replicates_in_any_chunking(tiny):
    bank, tg, ob = tiny
    key = jax.random.PRNGKey(7)
    states, trace = bank.run_replicates(key, tg, ob, 3)
    for chunk in (2,):  # three chunks, the last padded and masked
        run = run_log(bank, key, tg, ob, 3, chunk=chunk)
        for a, b in zip(
            jax.tree_util.tree_leaves(run.states), jax.tree_util.tree_leaves(states), strict=True
        ):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
        assert run.posterior.shape == (3, 6, 1)


def _stepwise_check(filt, key, tg, ob, num_samples):
    """The sampled check's oracle: a Python loop over steps in float64 NumPy, with the same
    key use (``key, k0 = split(key)``; per step ``key, ks, ku = split(key, 3)``)."""
    key, k0 = jax.random.split(key)
    state = filt.init(k0)
    res, pit, steps = [], [], []
    prev = float(np.asarray(filt.log_evidence(state))[0])
    for i in range(tg.shape[0]):
        key, ks, ku = jax.random.split(key, 3)
        ks = jax.random.split(ks, num_samples)
        one = lambda k, s=state, a=tg[i]: filt.sample_observation(k, s, a)  # noqa: E731
        draws = np.asarray(jax.vmap(one)(ks), dtype=float)
        mu, cov = draws.mean(0), np.cov(draws.T)
        res.append(np.linalg.solve(np.linalg.cholesky(cov), ob[i] - mu))
        pit.append((draws < ob[i]).mean(0))
        state = filt.update(ku, state, tg[i], ob[i])
        now = float(np.asarray(filt.log_evidence(state))[0])
        steps.append(now - prev)
        prev = now
    return np.array(res), np.array(pit), np.array(steps)


@pytest.mark.slow  # a one-type bank's compiles (the door test covers both paths)
def test_sampled_check_is_the_stepwise_check(tiny):
    from mechppl.analysis.model_quality import filter_predictive_check

    bank, tg, ob = tiny
    key = jax.random.PRNGKey(11)
    res, pit, steps = _stepwise_check(bank, key, tg, ob, 32)
    got = sampled_check(bank, key, tg, ob, num_samples=32, chunk=2)  # the same key use
    np.testing.assert_allclose(got.residuals, res, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(got.pit, pit, atol=1e-9)
    assert got.dof == 10
    assert got.chi2 == pytest.approx(float(np.sum(res**2)), rel=1e-4)
    assert got.log_score == pytest.approx(float(steps.sum()), rel=1e-5, abs=1e-4)
    ref = filter_predictive_check(lambda t: bank, ["free"], key, tg, ob, num_samples=32)["free"]
    np.testing.assert_array_equal(
        ref.residuals, sampled_check(bank, key, tg, ob, num_samples=32).residuals
    )


# --- refused input -----------------------------------------------------------------------

SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory):
    root = tmp_path_factory.mktemp("identify_bad")
    (root / "adir").mkdir()
    good = "target_x,target_y,obs_x,obs_y\n0.12,0,0.05,-0.04\n0.0,0.12,0.01,0.03\n"
    (root / "good.csv").write_text(good)
    (root / "afile").write_text("x")
    cwd = os.getcwd()
    os.chdir(root)
    mp = pytest.MonkeyPatch()

    def boom(*a, **k):
        raise AssertionError("work started before the input was checked")

    import mechppl.app.identify
    import mechppl.models.world

    mp.setattr(mechppl.app.identify, "identify", boom)
    mp.setattr(mechppl.models.world.World, "run", boom)
    yield root
    mp.undo()
    os.chdir(cwd)


def _snapshot(root: Path):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def _refused(argv, root, *needles):
    before = _snapshot(root)
    rc, out, err = _run(argv)
    assert rc == 2, (argv, err)
    assert err.startswith("mechppl: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in err, err
    assert _snapshot(root) == before


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["identify", "nope.csv"], ["no such file"]),
        (["identify", "adir"], ["unknown format"]),
        (["identify", "afile"], ["unknown format"]),
        (["identify", "good.csv", "--filter", "grid", "--particles", "100"], ["--particles"]),
        (["identify", "good.csv", "--replicates", "1"], ["--replicates"]),
        (["identify", "good.csv", "--hypotheses", "table-3.2"], ["--hypotheses needs"]),
        (["identify", "good.csv", "--types", "free,nope"], ["--types", "unknown mechanism"]),
        (["identify", "good.csv", "--types", "free,,fixed"], ["empty name"]),
        (["identify", "good.csv", "--types", "free,free"], ["twice"]),
        (["identify", "good.csv", "--filter", "quadrature", "--types", "latch-1"], ["latch-1"]),
        (["identify", "good.csv", "--plot", "x.txt"], ["--plot"]),
        (["identify", "good.csv", "--json", "adir"], ["--json"]),
        (["identify", "good.csv", "--json", "o.png", "--plot", "o.png"], ["same file"]),
        (["identify", "good.csv", "--sigma-obs", "0"], ["--sigma-obs"]),
        (["identify", "good.csv", "--check-top", "7"], ["--check-top"]),
        (["identify"], []),
        (["simulate", "table-3.2/free", "--targets", "0.1,0", "--log", "x.txt"], ["--log"]),
        (["simulate", "table-3.2/free", "--targets", "0.1,0", "--log", "adir"], ["--log"]),
        (
            [
                "simulate",
                "table-3.2/free",
                "--targets",
                "0.1,0",
                "--log",
                "a.csv",
                "--json",
                "a.csv",
            ],
            ["same file"],
        ),
    ],
)
def test_bad_identify_input_refused(sandbox, argv, needles):
    _refused(argv, sandbox, *needles)


CELL = st.one_of(
    st.sampled_from(["", "abc", "nan", "inf", "-inf", "1e999", "0.5", "-0.2", "0x1", '"']),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(max_size=5),
)


@SETTINGS
@given(
    row=st.integers(0, 2),
    col=st.integers(0, 4),
    cell=CELL,
    fmt=st.sampled_from(["csv", "json"]),
    header=st.sampled_from([list(COLUMNS), [*COLUMNS, "t"], ["target_x", "obs_x", "obs_y"]]),
)
def test_fuzz_bad_logs_refused_before_any_work(sandbox, row, col, cell, fmt, header):
    rows = [
        ["0.12", "0", "0.05", "-0.04", "0"],
        ["0", "0.12", "0.01", "0.03", "1"],
        ["-0.12", "0", "-0.05", "0.01", "2"],
    ]
    rows = [r[: len(header)] for r in rows]
    if col < len(header):
        rows[row][col] = cell
    text = ",".join(header) + "\n" + "\n".join(",".join(r) for r in rows) + "\n"
    try:
        parse_csv(text)
    except ValueError:
        pass
    else:
        assume(False)  # a valid log: not a refusal to test
    path = sandbox / f"fuzz.{fmt}"
    if fmt == "json":

        def val(v):
            try:
                return json.loads(v)
            except ValueError:
                return v

        text = json.dumps([dict(zip(header, map(val, r), strict=True)) for r in rows])
    path.write_text(text)
    try:
        _refused(["identify", path.name, "--no-plot"], sandbox, path.name)
    finally:
        path.unlink()


# --- slow: the six-type bank ------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(
    "instance",
    # not table-3.3/latch-2-1: 500 particles x 4 replicates on eval24 (seed 2) give it to
    # latch-1 (docs/logs.md)
    ["table-3.3/revolute-1", "table-3.3/prismatic-2", "table-3.3/fixed"],
)
def test_round_trip_six_types(tmp_path, instance):
    """simulate a known mechanism -> identify it with the default six-type bank -> the
    true type wins (500 particles per type, 4 replicates, the 24 actuation targets)."""
    log = tmp_path / "log.json"
    from mechppl.models import get_instance

    rc, _, err = _run(
        [
            "simulate",
            instance,
            "--targets",
            "eval24",
            "--noise",
            "thesis-ch5",
            "--seed",
            "2",
            "--log",
            str(log),
        ]
    )
    assert rc == 0, err
    rc, out, err = _run(
        [
            "identify",
            str(log),
            "--particles",
            "500",
            "--replicates",
            "4",
            "--check-top",
            "1",
            "--json",
            "--no-plot",
        ]
    )
    assert rc == 0, err
    r = json.loads(out)
    true_type = get_instance(instance).kind.name
    assert r["types"] == ["free", "fixed", "revolute", "prismatic", "latch-1", "latch-2"]
    assert r["best"] == true_type and r["posterior"][true_type]["p"] > 0.9, r["posterior"]


@pytest.mark.slow
@pytest.mark.parametrize("filt", ["grid", "quadrature"])
def test_round_trip_exact_filters(tmp_path, filt):
    log = tmp_path / "log.csv"
    rc, _, err = _run(
        [
            "simulate",
            "table-3.3/prismatic-2",
            "--targets",
            "eval24",
            "--noise",
            "thesis-ch3",
            "--log",
            str(log),
        ]
    )
    assert rc == 0, err
    rc, out, err = _run(["identify", str(log), "--filter", filt, "--json", "--no-plot"])
    assert rc == 0, err
    r = json.loads(out)
    assert r["best"] == "prismatic" and r["posterior"]["prismatic"]["p"] > 0.95  # quad: 0.988
    p = r["posterior"]["prismatic"]
    assert p["lo"] == p["p"] == p["hi"] and p["log_evidence_se"] == 0  # exact
