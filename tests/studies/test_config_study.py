"""Studies from a file (issue #12 items 1, 2, 7): the TOML schema, the generic runner, its
dataset, resuming, and the command line.

One small grid-filter study (two types, one strategy) is compiled once per module; the
resume, CLI and refusal tests reuse its compiled loop (the runner caches it by the config's
digest). The SIGKILL, Dask and thesis-equivalence checks are in ``test_config_study_slow.py``.
"""

import json
import shutil

import jax
import numpy as np
import pytest
import xarray as xr

from mechppl.cli import main
from mechppl.studies import runner
from mechppl.studies.config import ConfigError, bundled_configs, load_config, parse_config

SMALL = """\
# a small grid-filter study: two types, random actions
strategies = ["random"]

[study]
name = "small"

[hypotheses]
instances = ["table-3.2/fixed", "table-3.2/prismatic"]

[filter]
kind = "grid"
resolution = 0.05

[truth]
instances = ["table-3.2/fixed", "table-3.2/prismatic"]

[run]
trials = 5
steps = 4
batch_trials = 2
seed = 3
"""


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    base = tmp_path_factory.mktemp("cfgstudy")
    path = base / "small.toml"
    path.write_text(SMALL)
    cfg, text = load_config(path)
    ran = []
    out = base / "out"
    s = runner.run_config_study(
        cfg, out, config_text=text, progress=False, figures=False, on_batch=ran.append
    )
    ds = xr.load_dataset(out / "results.nc", engine="h5netcdf")
    return {"cfg": cfg, "path": path, "out": out, "summary": s, "ds": ds, "ran": ran}


# --- the schema ---------------------------------------------------------------------------------


def test_bundled_configs_are_the_thesis_studies():
    from mechppl.inference.grid import DEFAULT_MARGIN, DEFAULT_RESOLUTION
    from mechppl.studies.config import _filter_noise, _mechanisms
    from mechppl.studies.thesis import STUDIES, study_noise

    assert set(bundled_configs()) == {
        *STUDIES,
        "thesis-5.4",
        "spatial-3d",
        "spatial-3d-pose",
        "spatial-3d-vertical",
        "physics-types",
    }
    for name, spec in STUDIES.items():
        cfg, _ = load_config(f"{name}.toml")
        assert cfg.study.name == name
        assert _mechanisms(cfg.hypotheses, "h") == list(spec.pairs)
        assert _mechanisms(cfg.truth, "t") == list(spec.pairs)
        assert tuple(cfg.strategies) == spec.strategies
        assert cfg.actions.set == spec.action_set.mode
        # run_study's defaults: 10 trials, 10 steps, k = 10, seed 0, the ch. 3 noise
        assert (cfg.run.trials, cfg.run.steps, cfg.actions.k, cfg.run.seed) == (10, 10, 10, 0)
        noise = study_noise()
        assert _filter_noise(cfg.filter) == noise.filter and cfg.world.noise == "thesis-ch3"
        f = cfg.filter
        assert (f.kind, f.resolution, f.margin) == ("grid", DEFAULT_RESOLUTION, DEFAULT_MARGIN)
        assert f.transition == "normalised" and cfg.world.bias == 1.0
        # one batch per strategy: run_study's single vmap over every run
        assert cfg.run.keys == "thesis" and cfg.run.batch_trials == cfg.run.trials


def test_thesis_key_scheme_is_run_studys_keys():
    """Run (m, t) of strategy s gets split(fold_in(PRNGKey(seed), s), M * trials)[m*trials+t],
    as run_study (so the bundled configs give its numbers; the slow test runs both)."""
    cfg, _ = load_config("thesis-3.6.toml")
    cfg = cfg.model_copy(update={"run": cfg.run.model_copy(update={"trials": 3, "seed": 7})})
    for s in (0, 2):
        ref = np.asarray(jax.random.split(jax.random.fold_in(jax.random.PRNGKey(7), s), 30))
        got = np.asarray(runner.run_keys(cfg, 10, s, 1, 3))  # trials 1, 2
        assert got.shape == (10, 2, 2)
        for m in range(10):
            np.testing.assert_array_equal(got[m], ref[m * 3 + 1 : m * 3 + 3])
    # the default scheme: fold_in of the strategy, true mechanism and trial indices
    cfg = parse_config(SMALL)
    more = cfg.model_copy(update={"run": cfg.run.model_copy(update={"trials": 50})})
    a = np.asarray(runner.run_keys(cfg, 2, 0, 0, 5))
    b = np.asarray(runner.run_keys(more, 2, 0, 3, 5))  # another slice of a larger study
    np.testing.assert_array_equal(a[:, 3:5], b)
    base = jax.random.PRNGKey(3)
    ref = jax.random.fold_in(jax.random.fold_in(jax.random.fold_in(base, 0), 1), 4)
    np.testing.assert_array_equal(a[1, 4], np.asarray(ref))
    every = np.concatenate([np.asarray(runner.run_keys(cfg, 2, s, 0, 5)) for s in (0, 1)])
    assert len({tuple(k) for k in every.reshape(-1, 2)}) == 20  # all distinct


def test_the_bundled_thesis_5_4_config_is_the_chapter_5_study():
    """thesis-5.4.toml has the settings of mechppl.studies.chapter5 (no run): the bank's
    types, particles and noise, the Table 3.2 truths, the strategies, absolute actions,
    the world noise 0.025 / 0.01 m, 50 trials x 10 steps, and run_chapter5_study's keys:
    run r = m * trials + t of strategy s gets fold_in(fold_in(PRNGKey(seed), s), r)."""
    from mechppl.models.noise import Noise
    from mechppl.studies.chapter5 import CH5_STRATEGIES, CH5_TYPES, ch5_truths, make_ch5_bank
    from mechppl.studies.config import build_study

    cfg, _ = load_config("thesis-5.4.toml")
    built = build_study(cfg)
    bank, ref = built.filt, make_ch5_bank(steps=cfg.run.steps)
    assert bank.types == ref.types == CH5_TYPES
    assert (bank.n_particles, bank.noise, bank.proposal, bank.rejuvenation) == (
        ref.n_particles,
        ref.noise,
        ref.proposal,
        ref.rejuvenation,
    )
    assert (bank.resampling, bank.ess_threshold, bank.type_prior) == (
        ref.resampling,
        ref.ess_threshold,
        ref.type_prior,
    )
    assert bank.n_particles == 10_000 and bank.noise == Noise(0.10, 0.01)
    assert built.truths == ch5_truths(CH5_TYPES)
    assert tuple(cfg.strategies) == CH5_STRATEGIES
    assert built.world_noise == Noise(0.025, 0.01) and cfg.world.kind == "kinematic"
    assert all(w.bias == 1.0 and w.noise == built.world_noise for w in built.worlds)
    assert (cfg.actions.set, cfg.actions.k) == ("absolute", 10)
    assert (cfg.run.trials, cfg.run.steps, cfg.run.seed, cfg.run.keys) == (50, 10, 0, "chapter5")
    assert built.true_hypothesis == (0, 1, 2, 3, 4)
    got = np.asarray(runner.run_keys(cfg, 5, 2, 3, 6))  # strategy 2, trials 3..5
    base = jax.random.fold_in(jax.random.PRNGKey(0), 2)
    for m in range(5):
        for j, t in enumerate(range(3, 6)):
            ref_key = jax.random.fold_in(base, m * 50 + t)
            np.testing.assert_array_equal(got[m, j], np.asarray(ref_key))


def test_batches_cover_every_trial_once():
    cfg = parse_config(
        SMALL.replace('strategies = ["random"]', 'strategies = ["random", "racing"]')
    )
    bs = runner.plan_batches(cfg)
    assert [(b.strategy_index, b.t0, b.t1) for b in bs] == [
        (0, 0, 2),
        (0, 2, 4),
        (0, 4, 5),
        (1, 0, 2),
        (1, 2, 4),
        (1, 4, 5),
    ]
    assert len({b.name for b in bs}) == 6


def _with(old, new):
    assert old in SMALL
    return SMALL.replace(old, new)


@pytest.mark.parametrize(
    "text, words",
    [
        ("strategies = [", ["not valid TOML"]),
        (_with('kind = "grid"', 'kind = "kalman"'), ["filter", "grid", "particle", "quadrature"]),
        (_with("resolution = 0.05", "resolutoin = 0.05"), ["resolutoin", "allowed", "resolution"]),
        (
            _with("resolution = 0.05", "n_particles = 10"),
            ["filter.n_particles", "allowed", "transition"],
        ),
        (_with('strategies = ["random"]', 'strategies = ["rnd"]'), ["rnd", "racing", "entropy"]),
        (_with("trials = 5", "trials = 0"), ["run.trials", "greater than or equal to 1"]),
        (_with("steps = 4", "steps = 4.5"), ["run.steps", "integer"]),
        (_with("seed = 3", "seed = -1"), ["run.seed"]),
        (
            _with('"table-3.2/fixed", "table-3.2/prismatic"]\n\n[filter]', '"door"]\n\n[filter]'),
            ["hypotheses.instances", "door", "table-3.3/latch-2-2"],
        ),
        (SMALL.replace("[truth]\n", "[truth]\ninstances_ = []\n"), ["truth.instances_", "draw"]),
        (SMALL.split("[truth]")[0], ["missing", "truth"]),
        (_with("[run]", "[world]\nbias = 1.5\n[run]"), ["world.bias", "less than or equal to 1"]),
        (_with("[run]", '[world]\nnoise = "loud"\n[run]'), ["world.noise", "thesis-ch3", "none"]),
        (_with("[run]", "[world]\nsigma_obs = nan\n[run]"), ["world.sigma_obs", "finite"]),
        (
            _with('kind = "grid"', 'kind = "particle"'),
            ["filter.resolution", "kind 'particle'", "n_particles"],
        ),
        (
            _with('kind = "grid"\nresolution = 0.05', 'kind = "particle"'),
            ["hypotheses", "types", "'grid'"],
        ),
        (
            _with(
                'instances = ["table-3.2/fixed", "table-3.2/prismatic"]\n\n[filter]',
                'types = ["fixed"]\n\n[filter]',
            ),
            ["hypotheses.types", "pairs", "particle"],
        ),
        (
            _with("[run]", '[[truth.mechanisms]]\ntype = "revolute"\ntheta = [0.3]\n[run]'),
            ["truth.mechanisms[0]", "revolute", "2 parameters"],
        ),
        (
            _with(
                "[run]",
                '[[truth.mechanisms]]\ntype = "revolute"\n'
                "explicit = {pivot = [0.3, 0.0], radius = 0.2}\n[run]",
            ),
            ["truth.mechanisms[0]", "origin"],
        ),
        (_with("[run]", '[actions]\nset = "polar"\n[run]'), ["actions.set", "absolute"]),
        (_with("[run]", '[world]\nkind = "mujoco"\n[run]'), ["world.kind", "kinematic", "physics"]),
        (
            _with("[run]", '[world]\nkind = "physics"\nphysics = "real"\n[run]'),
            ["world.physics", "ideal", "realistic"],
        ),
        (
            _with("[run]", '[world]\nphysics = "ideal"\n[run]'),
            ["world.physics", "kind = 'physics'"],
        ),
        (
            _with("[run]", '[world]\nkind = "physics"\nbias = 0.9\n[run]'),
            ["world.bias", "physics", "kinematic"],
        ),
        (
            _with("[run]", '[hypotheses.draw]\ntypes = ["door"]\n[run]'),
            ["hypotheses.draw.types", "door", "latch-2"],
        ),
    ],
)
def test_config_errors_name_the_key_and_the_allowed_values(text, words):
    from mechppl.studies.config import build_study

    with pytest.raises(ConfigError) as e:
        build_study(parse_config(text, source="c.toml"))
    msg = str(e.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)


def test_a_study_from_explicit_parameters():
    from mechppl.studies.config import _mechanisms

    text = _with(
        "[run]",
        '[[truth.mechanisms]]\ntype = "revolute"\nname = "door"\n'
        "explicit = {pivot = [0.3, 0.0], radius = 0.3}\n"
        '[[truth.mechanisms]]\ntype = "prismatic"\ntheta = [0.5]\n[run]',
    )
    truths = _mechanisms(parse_config(text).truth, "truth")
    assert [m.name for m in truths] == [
        "table-3.2/fixed",
        "table-3.2/prismatic",
        "door",
        "prismatic",
    ]
    assert truths[2].params == pytest.approx({"r": 0.3, "alpha0": -np.pi})
    assert truths[3].params == {"phi": 0.5}


# --- the runner -----------------------------------------------------------------------------------


def test_small_study_dataset(small):
    ds, cfg = small["ds"], small["cfg"]
    assert dict(ds.sizes) == {
        "strategy": 1,
        "true_mechanism": 2,
        "trial": 5,
        "push": 4,
        "step": 5,
        "hypothesis": 2,
        "type": 2,
        "xy": 2,
        "action_index": 8,
    }
    assert ds.posterior.dims == ("strategy", "true_mechanism", "trial", "step", "hypothesis")
    # the config and the version in the attributes; CF attributes on every variable
    assert ds.attrs["config"] == SMALL and ds.attrs["config_digest"] == cfg.digest()
    assert parse_config(ds.attrs["config"]) == cfg
    from mechppl.io import package_version

    assert ds.attrs["mechppl_version"] == package_version()
    assert ds.attrs["Conventions"] == "CF-1.10"
    for name in [*ds.data_vars, *ds.coords]:
        assert "long_name" in ds[name].attrs, name
        if ds[name].dtype.kind in "if":
            assert "units" in ds[name].attrs, name
    post = ds.posterior.values
    np.testing.assert_allclose(post.sum(-1), 1.0, atol=1e-5)
    np.testing.assert_allclose(post[..., 0, :], 0.5, atol=1e-6)  # uniform prior
    # P(true type) and P(true) from the posterior (here each type has one pair)
    for m in range(2):
        np.testing.assert_allclose(ds.p_true_type.values[:, m], post[:, m, ..., m], atol=1e-12)
        np.testing.assert_allclose(ds.p_true.values[:, m], post[:, m, ..., m], atol=1e-12)
    # log evidence of a type = its pair's here; the log Bayes factor equals the log
    # posterior odds less the log prior odds
    np.testing.assert_allclose(ds.log_type_evidence.values, ds.log_evidence.values, atol=1e-9)
    lbf = runner.log_bayes_factors(ds)
    assert lbf.dims == ("strategy", "true_mechanism", "trial", "step", "rival")
    for m in range(2):
        r = 1 - m
        odds = np.log(post[:, m, ..., m]) - np.log(post[:, m, ..., r])
        ok = post[:, m, ..., r] > 1e-30
        np.testing.assert_allclose(lbf.values[:, m, ..., r][ok], odds[ok], atol=1e-4)
        assert np.isnan(lbf.values[:, m, ..., m]).all()
    # the fixed type never moves the handle: its runs' observations are noise about 0
    fixed = ds.observation.values[:, 0]
    assert np.abs(fixed).max() < 0.06 and np.abs(ds.true_handle.values[:, 0]).max() < 1e-6


def test_small_study_dataset_matches_an_offline_filter(small):
    """The closed loop's recorded posterior is the filter run offline on the recorded
    targets and observations (the grid filter's update takes no randomness)."""
    from mechppl.inference import run_filter
    from mechppl.studies.config import build_study

    ds = small["ds"]
    filt = build_study(small["cfg"]).filt
    for m, t in ((0, 1), (1, 3)):
        sel = ds.isel(strategy=0, true_mechanism=m, trial=t)
        _, trace = run_filter(
            filt, jax.random.PRNGKey(0), sel.target.values, sel.observation.values
        )
        np.testing.assert_allclose(
            np.asarray(trace.log_evidence), sel.log_evidence.values, rtol=1e-5, atol=1e-4
        )
        np.testing.assert_allclose(np.asarray(trace.posterior), sel.posterior.values, atol=1e-5)


def test_small_study_summary_and_files(small):
    s, out, ds = small["summary"], small["out"], small["ds"]
    assert s["files"] == ["results.nc", "summary.json"]  # figures: see the CLI test
    names = sorted(p.name for p in out.iterdir())
    # .mechppl.lock: the folder's lock while a study runs (docs/studies.md), left in place
    assert names == sorted(
        [*s["files"], ".mechppl.lock", "batches", "config.toml", "manifest.json"]
    )
    assert json.loads((out / "summary.json").read_text())["strategies"] == json.loads(
        json.dumps(s["strategies"])
    )
    v = s["strategies"]["random"]
    ptt = ds.p_true_type.values[0]  # (M, N, T+1)
    assert v["p_true_type_final"] == pytest.approx(ptt[..., -1].mean(), abs=1e-12)
    assert "p_true_type_after_5" not in v  # 4 steps: no "after 5"
    wrong = ds.type_posterior.values[0, :, :, -1].argmax(-1) != np.arange(2)[:, None]
    assert v["type_errors"] == int(wrong.sum()) and v["runs"] == 10
    assert s["batches_run"] == 3 and s["batches_resumed"] == 0
    assert [b.name for b in small["ran"]] == [b.name for b in runner.plan_batches(small["cfg"])]


def test_posteriors_read_by_arviz(small):
    az = pytest.importorskip("arviz")
    ds = xr.open_dataset(small["out"] / "results.nc", engine="h5netcdf")
    idata = runner.to_inference_data(ds)
    p = idata.posterior["p_hypothesis"]
    assert p.dims[:2] == ("chain", "draw") and p.sizes["draw"] == 5
    np.testing.assert_array_equal(p.values[0], np.moveaxis(ds.posterior.values, 2, 0))
    tab = az.summary(idata, var_names=["p_hypothesis"], kind="stats")
    want = ds.posterior.isel(strategy=0, true_mechanism=1, step=3, hypothesis=1).mean("trial")
    row = tab.loc["p_hypothesis[random, table-3.2/prismatic, 3, table-3.2/prismatic]"]
    assert row["mean"] == pytest.approx(float(want), abs=1e-3)


def test_resume_from_a_partial_folder_gives_the_same_dataset(small, tmp_path):
    """A folder as a killed run leaves it: some batches, a temporary file of an unfinished
    write, a corrupt batch, no results.nc / summary.json. The resumed study runs the
    missing batches only and gives the identical dataset."""
    out = tmp_path / "partial"
    shutil.copytree(small["out"], out)
    bdir = out / "batches"
    names = sorted(p.name for p in bdir.iterdir())
    (bdir / names[0]).unlink()
    (bdir / names[2]).write_bytes((bdir / names[2]).read_bytes()[:100])  # truncated
    (bdir / f".{names[0]}.abc.tmp.npz").write_bytes(b"half")
    for f in ("results.nc", "summary.json"):
        (out / f).unlink()
    ran = []
    s = runner.run_config_study(
        small["cfg"], out, config_text=SMALL, progress=False, figures=False, on_batch=ran.append
    )
    assert sorted(b.name for b in ran) == [names[0], names[2]]
    assert (s["batches_run"], s["batches_resumed"]) == (2, 1)
    assert not list(bdir.glob(".*"))  # the temporary file is gone
    xr.testing.assert_identical(xr.load_dataset(out / "results.nc"), small["ds"])


@pytest.mark.slow
def test_the_host_loop_batch_on_kinematic_worlds_is_the_jitted_batch(small):
    """The physics path of the runner (run_host_batch: the host loop, worlds stepped
    outside jit) given the study's kinematic worlds reproduces the jitted batch file:
    same keys, same actions, observations and posteriors."""
    from mechppl.studies.config import build_study

    cfg = small["cfg"]
    built = build_study(cfg)
    b = runner.plan_batches(cfg)[0]  # trials 0, 1
    got = runner.run_host_batch(cfg, b, built, built.worlds)
    with np.load(small["out"] / "batches" / b.name) as z:
        for f in runner.FIELDS:
            assert got[f].shape == z[f].shape and got[f].dtype == z[f].dtype, f
        np.testing.assert_array_equal(got["action"], z["action"])
        np.testing.assert_array_equal(got["valid"], z["valid"])
        for f in ("targets", "observations", "true_handles", "posterior"):
            np.testing.assert_allclose(got[f], z[f], atol=1e-5, err_msg=f)
        np.testing.assert_allclose(got["log_evidence"], z["log_evidence"], rtol=1e-5, atol=1e-3)


PHYSICS = _with("[run]", '[world]\nkind = "physics"\nphysics = "ideal"\n[run]').replace(
    "trials = 5\nsteps = 4", "trials = 4\nsteps = 2"
)  # batches of 2 trials x 2 true mechanisms: the shape the (slow) test above compiled


def test_a_physics_world_study_runs_and_resumes(tmp_path):
    """world.kind = "physics": the MuJoCo world, host-stepped; the dataset records it, the
    fixed handle stays put and the drawer's handle on its axis (the physics, not the
    kinematic model), and a resumed study gives the identical dataset (keys by index)."""
    cfg = parse_config(PHYSICS)
    assert cfg.world.kind == "physics" and cfg.digest() != parse_config(SMALL).digest()
    out = tmp_path / "phys"
    s = runner.run_config_study(cfg, out, config_text=PHYSICS, progress=False, figures=False)
    ds = xr.load_dataset(out / "results.nc", engine="h5netcdf")
    assert (ds.attrs["world_kind"], ds.attrs["world_physics"]) == ("physics", "ideal")
    assert s["world"] == "physics (ideal physics, MuJoCo)" and s["batches_run"] == 2
    assert dict(ds.sizes)["trial"] == 4 and dict(ds.sizes)["push"] == 2
    post = ds.posterior.values
    np.testing.assert_allclose(post.sum(-1), 1.0, atol=1e-5)
    np.testing.assert_allclose(post[..., 0, :], 0.5, atol=1e-6)
    h = ds.true_handle.values  # (S, M, N, T, 2)
    assert np.abs(h[:, 0]).max() < 1e-6  # fixed: the handle never moves
    np.testing.assert_allclose(h[:, 1, ..., 0], h[:, 1, ..., 1], atol=2e-3)  # phi = pi/4
    assert np.abs(h[:, 1]).max() > 0.01  # the drawer moved
    assert np.abs(ds.observation.values - h).max() < 0.06  # sigma_obs 0.01 m
    # resume: drop a batch and the results, run again
    again = tmp_path / "again"
    shutil.copytree(out, again)
    (again / "batches" / runner.plan_batches(cfg)[1].name).unlink()
    for f in ("results.nc", "summary.json"):
        (again / f).unlink()
    s2 = runner.run_config_study(cfg, again, config_text=PHYSICS, progress=False, figures=False)
    assert (s2["batches_run"], s2["batches_resumed"]) == (1, 1)
    xr.testing.assert_identical(xr.load_dataset(again / "results.nc", engine="h5netcdf"), ds)


def test_an_interrupted_run_leaves_no_result_a_later_run_takes_as_finished(small, tmp_path, capsys):
    """Interrupted after two batches: no results.nc or summary.json; the CLI resumes it
    (quiet: nothing printed) with the figures, and the dataset is the uninterrupted one's."""
    out = tmp_path / "killed"

    def die(b):
        if b.t0 == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        runner.run_config_study(small["cfg"], out, config_text=SMALL, progress=False, on_batch=die)
    assert sorted(p.name for p in out.iterdir()) == [
        ".mechppl.lock",
        "batches",
        "config.toml",
        "manifest.json",
    ]
    assert len(list((out / "batches").iterdir())) == 2  # the batch in hand was written
    capsys.readouterr()
    rc = main(["study", str(small["path"]), "--out", str(out), "--quiet"])
    assert rc == 0 and capsys.readouterr() == ("", "")
    xr.testing.assert_identical(xr.load_dataset(out / "results.nc"), small["ds"])
    s = json.loads((out / "summary.json").read_text())
    figs = ["evidence.png", "posterior_random.png", "strategies.png"]
    assert s["files"] == sorted(["results.nc", "summary.json", *figs])
    assert (s["batches_run"], s["batches_resumed"]) == (1, 2)
    assert all((out / f).stat().st_size > 10_000 for f in figs)
    for key in ("p_true_type_final", "type_errors", "p_true_final", "type_ece"):
        assert s["strategies"]["random"][key] == small["summary"]["strategies"]["random"][key]


def test_cli_study_list(capsys):
    assert main(["study", "--list"]) == 0
    o, _ = capsys.readouterr()
    assert "thesis-3.5" in o and "thesis-3.6.toml" in o
    # the bundled config and the dedicated study of the same name, told apart
    assert "thesis-5.4.toml" in o
    line = next(x for x in o.splitlines() if x.split()[:1] == ["thesis-5.4"])
    assert "mechppl.studies.chapter5" in line and "thesis-5.4.toml" in line


def _user_error(capsys, argv, *words):
    rc = main(argv)
    _, err = capsys.readouterr()
    assert rc == 2, err
    assert err.startswith("mechppl: error: ") and err.count("\n") == 1, err
    for w in words:
        assert w in err, (w, err)


def test_a_different_config_on_an_existing_out_is_refused(small, tmp_path, capsys):
    other = tmp_path / "other.toml"
    other.write_text(SMALL.replace("seed = 3", "seed = 4"))
    before = sorted(p.name for p in small["out"].rglob("*"))
    _user_error(capsys, ["study", str(other), "--out", str(small["out"])], "different config")
    assert sorted(p.name for p in small["out"].rglob("*")) == before
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "notes.txt").write_text("mine")
    _user_error(capsys, ["study", str(other), "--out", str(junk)], "not a study folder")
    old = tmp_path / "old"
    shutil.copytree(small["out"], old)
    man = json.loads((old / "manifest.json").read_text())
    (old / "manifest.json").write_text(json.dumps({**man, "mechppl_version": "0.0.1"}))
    _user_error(capsys, ["study", str(small["path"]), "--out", str(old)], "0.0.1")
    _user_error(capsys, ["study", str(small["path"]), "--trials", "2"], "--trials", "config")
    _user_error(capsys, ["study", "thesis-3.6", "--dask", "local"], "--dask", "thesis-3.6.toml")
    _user_error(capsys, ["study", str(small["path"]), "--dask", "udp://x"], "--dask")
    _user_error(capsys, ["study", str(tmp_path / "none.toml")], "does not exist")
    _user_error(capsys, ["study"], "NAME")


def test_the_docs_example_config_is_valid():
    """docs/studies.md's example builds: names, reproducible prior draws, the overridden
    noise and bias."""
    import re
    from pathlib import Path

    from mechppl.studies.config import build_study

    doc = (Path(__file__).resolve().parents[2] / "docs" / "studies.md").read_text()
    text = re.search(r"```toml\n(.*?)```", doc, re.S).group(1)
    built = build_study(parse_config(text))
    assert built.hypothesis_names[-1] == "wide door" and len(built.hypothesis_names) == 4
    assert built.truth_names[1:] == tuple(f"revolute~{i}" for i in range(4))
    assert built.true_hypothesis == (0, -1, -1, -1, -1)  # draws are no hypothesis
    assert built.filter_noise.sigma_obs == 0.05 and built.worlds[0].bias == 0.9
    again = build_study(parse_config(text))
    assert [m.theta for m in again.truths] == [m.theta for m in built.truths]
    assert len({m.theta for m in built.truths[1:]}) == 4


def test_key_scheme_names_are_the_key_functions():
    from mechppl.studies.config import KEY_SCHEMES
    from mechppl.studies.keys import KEY_FUNCTIONS

    assert tuple(KEY_FUNCTIONS) == KEY_SCHEMES


def test_a_config_with_no_overrides_is_the_config():
    """The dedicated studies' configs are written back as TOML (mechppl.studies.overrides):
    the round trip keeps every value (the digest), and overrides change only their keys."""
    from mechppl.studies.overrides import config_with

    for name in bundled_configs():
        cfg, _ = load_config(f"{name}.toml")
        again, text = config_with(f"{name}.toml", {}, comment="a\nb")
        assert again.digest() == cfg.digest() and text.startswith("# a\n# b\n")
    more, _ = config_with("thesis-3.6.toml", {"run": {"trials": 3}, "filter": {"margin": None}})
    assert more.run.trials == 3 and more.filter.margin is None
    assert more.run.steps == cfg.run.steps if name == "thesis-3.6" else True
