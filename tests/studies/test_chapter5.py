"""The thesis-5.4 study (issue #11 item 3): its summary from known runs, its CLI, and —
slow — a small run end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mechppl.cli import CH5_STRATEGY_CHOICES, main
from mechppl.studies.chapter5 import (
    CH5_STRATEGIES,
    THESIS_CH5,
    ch5_truths,
    format_ch5_table,
    make_ch5_bank,
    summarise_ch5,
)


def test_cli_strategy_choices_match_the_study():
    assert CH5_STRATEGY_CHOICES == CH5_STRATEGIES


def test_summary_counts_and_moments_from_known_runs():
    """Misclassifications, the confusion matrix, actuation mean/SD (correct and all runs)
    and the unreliable counts, from hand-made runs with known answers."""
    bank = make_ch5_bank(100)
    truths = ch5_truths(bank.types)
    names = list(bank.hypothesis_names)
    H, T = len(names), 2
    world_index = np.repeat(np.arange(H), 2)  # two runs per true type
    R = len(world_index)
    est = world_index.copy()
    est[4] = names.index("prismatic")  # one revolute run (runs 4, 5) taken for a prismatic
    post = np.full((R, T + 1, H), 1.0 / H)
    post[np.arange(R), -1, :] = 0.0
    post[np.arange(R), -1, est] = 1.0
    err = np.arange(R, dtype=float)
    min_ess = np.full((R, H), 100.0)
    min_ess[0, names.index("free")] = 0.5  # flagged (< 0.01 * 100)
    res = {
        "posterior": post,
        "log_evidence": np.zeros((R, T + 1, H)),
        "estimated_type": est,
        "actuation_error_cm": err,
        "min_ess": min_ess,
        "n_accepted": np.zeros((R, H), int),
        "n_proposed": np.zeros((R, H), int),
    }
    timing = {"compile_seconds": 1.0, "run_seconds": 2.0, "seconds_per_step": 0.1}
    s = summarise_ch5(
        bank,
        truths,
        world_index,
        {"random": res},
        {"random": timing},
        config={
            "seed": 0,
            "runs": 2,
            "steps": 2,
            "n_particles": 100,
            "rejuvenation": None,
            "proposal": "bootstrap",
        },
    )
    r = s["strategies"]["random"]
    assert r["misclassified_total"] == 1 and r["runs_total"] == R
    rev = r["per_type"]["revolute"]
    assert rev["misclassified"] == 1 and rev["runs"] == 2
    assert rev["actuation_error_cm_all"]["mean"] == pytest.approx(4.5)
    assert rev["actuation_error_cm_all"]["sd"] == pytest.approx(np.std([4.0, 5.0], ddof=1))
    assert rev["actuation_error_cm_correct"]["mean"] == pytest.approx(5.0)
    conf = np.array(r["confusion_matrix"]["counts"])
    assert conf.sum() == R and conf[names.index("revolute"), names.index("prismatic")] == 1
    assert np.trace(conf) == R - 1
    assert r["per_type"]["free"]["true_type_evidence_flagged"] == 1
    assert r["unreliable"]["runs_any_type_flagged"] == 1
    assert s["thesis"]["misclassified"] == THESIS_CH5["misclassified"]
    table = format_ch5_table(s)
    assert "| revolute | 1 / 2 (2) |" in table and "1 of 10 misclassified" in table
    json.dumps(s)  # serialisable


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["--strategies", "random,foo"], "--strategies must be"),
        (["--strategies", "random,random"], "--strategies must be"),
        (["--noise", "none"], "--noise is not an option of thesis-5.4"),
        (["--rejuvenation", "sometimes"], "invalid choice"),
        (["--particles", "0"], "--particles"),
    ],
)
def test_cli_refuses_bad_options_before_work(tmp_path, capsys, argv, msg):
    rc = main(["study", "thesis-5.4", "--out", str(tmp_path / "o"), *argv])
    err = capsys.readouterr().err
    assert rc == 2 and msg in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_cli_chapter5_options_are_refused_for_other_studies(capsys):
    rc = main(["study", "thesis-3.6", "--rejuvenation", "mh"])
    assert rc == 2 and "options of thesis-5.4" in capsys.readouterr().err


@pytest.mark.slow
def test_small_study_end_to_end(tmp_path):
    """300 particles/type, 2 runs × 3 actions per true type, random and infogain, MH:
    every output written, the dataset and the summary agree, keys independent of batch."""
    import xarray as xr

    from mechppl.studies.chapter5 import run_chapter5_study

    kw = dict(
        runs=2,
        steps=3,
        n_particles=300,
        strategies=("random", "infogain"),
        rejuvenation="mh",
        progress=False,
        verbose=False,
    )
    s = run_chapter5_study(out=tmp_path / "a", batch=4, **kw)
    for f in (
        "results.nc",
        "summary.json",
        "table.md",
        "posterior.png",
        "actuation.png",
        "overlay_typical.png",
        "overlay_worst.png",
        "reliability.png",
    ):
        assert (tmp_path / "a" / f).stat().st_size > 100, f
    ds = xr.open_dataset(tmp_path / "a" / "results.nc")
    for st in ("random", "infogain"):
        est = ds["estimated_type"].sel(strategy=st).values  # (true_mechanism, trial)
        mis = int((est != ds["true_hypothesis"].values[:, None]).sum())
        assert mis == s["strategies"][st]["misclassified_total"]
        np.testing.assert_allclose(ds["posterior"].sel(strategy=st).values.sum(-1), 1.0, atol=1e-5)
    # same seed, another batch size: the same runs
    s2 = run_chapter5_study(out=None, batch=3, figures=False, **kw)
    # one strategy alone repeats its runs of the full study (its keys are folded from its
    # id in CH5_STRATEGIES, not from its position in `strategies`: before, infogain alone
    # got random's keys)
    s3 = run_chapter5_study(out=None, batch=4, figures=False, **{**kw, "strategies": ("infogain",)})
    drop = lambda d: {k: v for k, v in d.items() if k != "timing"}  # noqa: E731
    assert drop(s3["strategies"]["infogain"]) == drop(s["strategies"]["infogain"])
    for st in ("random", "infogain"):
        a, b = s["strategies"][st], s2["strategies"][st]
        assert a["misclassified_total"] == b["misclassified_total"]
        assert a["actuation_error_cm_all"]["mean"] == pytest.approx(
            b["actuation_error_cm_all"]["mean"], rel=1e-5
        )


def test_racing_alone_has_the_full_studys_racing_keys():
    """``--strategies racing`` gives racing its key id in CH5_STRATEGIES, so its runs are
    the full study's racing runs: run r = m * runs + t gets
    fold_in(fold_in(PRNGKey(seed), 2), r)."""
    import jax

    from mechppl.studies.chapter5 import ch5_config
    from mechppl.studies.runner import run_keys

    full, _ = ch5_config(seed=7, runs=3, steps=2, n_particles=10)
    alone, _ = ch5_config(seed=7, runs=3, steps=2, n_particles=10, strategies=("racing",))
    si = full.strategies.index("racing")
    keys = np.asarray(run_keys(alone, 5, 0, 0, 3))
    np.testing.assert_array_equal(keys, np.asarray(run_keys(full, 5, si, 0, 3)))
    base = jax.random.fold_in(jax.random.PRNGKey(7), 2)
    old = [np.asarray(jax.random.fold_in(base, r)) for r in range(15)]
    np.testing.assert_array_equal(keys.reshape(15, 2), np.stack(old))


def test_strategy_key_ids_are_stable_names_not_positions():
    from mechppl.studies.chapter5 import CH5_STRATEGIES, strategy_key_id

    assert [strategy_key_id(s) for s in CH5_STRATEGIES] == list(range(len(CH5_STRATEGIES)))
    other = strategy_key_id("my-strategy")
    assert other >= len(CH5_STRATEGIES) and other == strategy_key_id("my-strategy")


def test_both_latches_gives_six_types_and_truths():
    """--both-latches: Latch 2 in the bank and among the Table 3.2 truths."""
    bank = make_ch5_bank(100, both_latches=True, rejuvenation="mh", proposal="adapted")
    names = bank.hypothesis_names
    assert names == ("free", "fixed", "revolute", "prismatic", "latch-1", "latch-2")
    truths = ch5_truths(bank.types)
    assert [m.label for m in truths][-1] == "table-3.2/latch-2"
    assert bank.rejuvenation == "mh" and bank.proposal == "adapted" and bank.history == 10
