"""One filter description (``mechppl.inference.spec``): every built-in filter round-trips
through its ``FilterSpec``, the factories of the identify app, the ``Identifier``'s saved
configuration and TOML studies all build through it, and a new kind — the test-only toy
filter (``tests/toy_filter.py``, one ``register_filter`` line) — runs through
``identify``, a TOML study and the ``Identifier`` with no other edit."""

import json
import warnings

import jax
import numpy as np
import pytest
import xarray as xr
from toy_filter import ToyFilter

import mechppl as mp
from mechppl.app.identifier import filter_config, filter_from_config
from mechppl.app.identify import identify, make_filter, to_json
from mechppl.inference import GridFilter, ParticleBank, QuadratureFilter
from mechppl.inference.quadrature import theta_grid
from mechppl.inference.spec import (
    FilterSpec,
    LearnedNoise,
    build_filter,
    filter_names,
    kind_of,
    register_filter,
    spec_of,
)
from mechppl.logs import RobotLog
from mechppl.models import (
    TABLE_3_2,
    TABLE_3_3,
    Controller,
    Disc,
    Noise,
    World,
    get_instance,
    resolve_noise,
)
from mechppl.studies import runner
from mechppl.studies.config import ConfigError, parse_config

TARGETS = np.array([[0.12, 0.0], [0.12, 0.1], [0.0, 0.1], [-0.1, 0.0]])


def _built_ins():
    return [
        ParticleBank(),
        ParticleBank(
            types=("free", "latch-2"),
            n_particles=50,
            rejuvenation="mh",
            type_prior=(0.25, 0.75),
            observation=Disc(0.03),
            controller=Controller(0.01, 50),
        ),
        GridFilter(TABLE_3_3),
        GridFilter(TABLE_3_2, prior=np.arange(1.0, 7.0), transition="unnormalised-ablation"),
        QuadratureFilter(),
        QuadratureFilter(("free", "prismatic"), grids={"prismatic": theta_grid("prismatic", (9,))}),
        build_filter(FilterSpec("grid", TABLE_3_2, learned=LearnedNoise((0.01, 0.05)))),
        build_filter(FilterSpec("particle", ("free",), learned=LearnedNoise((0.01,), (0.1, 0.2)))),
    ]


def test_every_built_in_filter_round_trips_through_its_spec():
    for f in _built_ins():
        spec = spec_of(f)
        assert build_filter(spec) == f, spec
        if spec.grids is None:  # hashable unless it holds θ arrays
            hash(spec)
    assert filter_names()[:3] == ("particle", "grid", "quadrature")


def test_the_factories_build_through_the_spec():
    spec = FilterSpec("particle", ("free",), noise=Noise(0.10, 0.01), n_particles=30)
    assert make_filter("particle", types=("free",), n_particles=30) == build_filter(spec)
    assert make_filter("quadrature") == QuadratureFilter(noise=Noise(0.10, 0.01))
    with pytest.raises(ValueError, match="covers free, fixed, revolute, prismatic only"):
        make_filter("quadrature", types=("latch-1",))
    with pytest.warns(DeprecationWarning, match="closed_form"):
        from mechppl.app.identify import QUADRATURE_TYPES
    assert QUADRATURE_TYPES == ("free", "fixed", "revolute", "prismatic")
    bank = make_filter("particle", n_particles=20)
    assert filter_from_config(json.loads(json.dumps(filter_config(bank)))) == bank


def test_the_registry_refuses_what_it_cannot_build(monkeypatch):
    import mechppl.inference.spec as spec_module

    monkeypatch.setattr(spec_module, "_FILTERS", dict(spec_module._FILTERS))  # restored after
    with pytest.raises(ValueError, match=r"unknown filter 'partcle' \(did you mean 'particle'"):
        build_filter(FilterSpec("partcle"))
    with pytest.raises(ValueError, match="the grid filter takes no n_particles"):
        build_filter(FilterSpec("grid", TABLE_3_3, n_particles=3))
    with pytest.raises(ValueError, match="learned noise sets"):
        build_filter(FilterSpec("grid", TABLE_3_3, noise=Noise(0.01, 0.1), learned=LearnedNoise()))
    with pytest.raises(ValueError, match="already registered"):
        register_filter("grid", ToyFilter.from_spec)
    with pytest.raises(ValueError, match="not a registered filter"):
        spec_of(object())
    with pytest.raises(ValueError, match="cannot hold"):
        spec_of(GridFilter(TABLE_3_2[:1], cells={0: np.array([[0.0, 0.0], [0.05, 0.0]])}))
    register_filter("bad", lambda s: object())
    with pytest.raises(TypeError, match="no BeliefFilter"):
        build_filter(FilterSpec("bad"))


def test_resolve_noise_is_the_presets_with_overrides():
    r = resolve_noise("thesis-ch5", sigma_obs=0.02, world_sigma_trans=0.0)
    assert r.filter == Noise(0.10, 0.02) and r.world == Noise(0.0, 0.01)
    assert r.name == "thesis-ch5+sigma_obs+world_sigma_trans"
    learned = resolve_noise("learned", sigma_trans=0.02)
    assert learned.filter is None and learned.learned_sigma_trans == (0.02,)
    assert learned.world == resolve_noise("thesis-ch3").world
    with pytest.raises(ValueError, match="did you mean 'thesis-ch5'"):
        resolve_noise("thesis-ch6")
    with pytest.raises(ValueError, match="learns sigma_obs"):
        resolve_noise("learned", sigma_obs=0.01)


# --- the toy filter, a new kind ---------------------------------------------------------


def test_the_toy_is_a_registered_kind():
    toy = ToyFilter()
    assert kind_of(toy) == "toy" and build_filter(spec_of(toy)) == toy
    assert make_filter("toy") == toy and build_filter(FilterSpec("toy", noise=(0.0, 0.05))) != toy
    with pytest.raises(ValueError, match="did you mean 'toy'"):
        build_filter(FilterSpec("tyo"))
    with pytest.raises(ValueError, match="the toy filter takes no n_particles"):
        build_filter(FilterSpec("toy", n_particles=3))


@pytest.fixture(scope="module")
def free_log():
    run = World(get_instance("table-3.2/free"), Noise(0.0, 0.01)).run(jax.random.key(0), TARGETS)
    return RobotLog(TARGETS, np.asarray(run.observations, float))


def test_identify_runs_the_toy(free_log):
    ident = identify(free_log, ToyFilter(), check_top=0)
    assert ident.filter == "toy" and ident.types == ("fixed", "free")
    assert ident.posterior[1] > 0.99 and ident.estimates[0].type == "free"
    np.testing.assert_allclose(ident.posterior_lo, ident.posterior)
    assert to_json(ident)["filter"]["description"].startswith("toy filter over fixed, free")


TOY_STUDY = """\
strategies = ["random", "racing"]

[study]
name = "toy"

[hypotheses]
types = ["fixed", "free"]

[filter]
kind = "toy"
noise = "thesis-ch5"

[truth]
instances = ["table-3.2/fixed", "table-3.2/free"]

[run]
trials = 2
steps = 3
batch_trials = 2
"""


def test_a_toml_study_runs_the_toy(tmp_path):
    cfg = parse_config(TOY_STUDY)
    summary = runner.run_config_study(cfg, tmp_path / "out", progress=False, figures=False)
    assert summary["filter"] == "toy"
    ds = xr.load_dataset(tmp_path / "out" / "results.nc", engine="h5netcdf")
    assert ds.attrs["filter_kind"] == "toy" and ds["p_true_type"].sizes["strategy"] == 2
    assert float(ds["p_true_type"].isel(step=-1).min()) > 0.9  # every run, both truths
    with pytest.raises(ConfigError, match="'grid', 'particle', 'quadrature', .*'toy'"):
        parse_config(TOY_STUDY.replace('kind = "toy"', 'kind = "tooy"'))
    with pytest.raises(ConfigError, match="the toy filter takes no prior"):
        from mechppl.studies.config import build_study

        build_study(parse_config(TOY_STUDY.replace("[filter]", "prior = [0.5, 0.5]\n[filter]")))


def test_the_identifier_runs_the_toy(tmp_path):
    ident = mp.Identifier(ToyFilter(), strategy="racing", seed=0)
    for _ in range(3):
        target = ident.propose_action()
        ident.update(target, target)  # the handle went where it was pushed: free
    assert ident.posterior()["free"] > 0.99 and ident.summary().posterior["free"] > 0.99
    assert ident.explains_data() and ident.diagnosis() == ""
    assert mp.Identifier("toy").filter == ToyFilter()  # by name
    assert mp.Identifier(FilterSpec("toy")).filter == ToyFilter()  # by spec
    with pytest.raises(ValueError, match="can save a ParticleBank"):
        ident.save(tmp_path / "toy.npz")


def test_the_capabilities_are_typed_protocols():
    from mechppl.inference.base import (
        CountsUnexplained,
        HasLogMarginal,
        HasPredictive,
        HasStateEntropy,
        HasTypePrior,
    )

    grid, bank, quad, toy = GridFilter(TABLE_3_2), ParticleBank(), QuadratureFilter(), ToyFilter()
    assert isinstance(grid, HasPredictive) and isinstance(bank, HasPredictive)
    assert not isinstance(quad, HasPredictive) and not isinstance(toy, HasPredictive)
    assert isinstance(grid, HasStateEntropy) and not isinstance(bank, HasStateEntropy)
    assert isinstance(grid, HasLogMarginal) and isinstance(bank, HasTypePrior)
    assert isinstance(bank, CountsUnexplained) and not isinstance(quad, CountsUnexplained)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not isinstance(toy, CountsUnexplained)
