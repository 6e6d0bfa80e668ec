"""A new type is one module (``tests/toy_type.py``): by its ``module:attr`` name it runs
through ``identify``, a TOML study and the ``Identifier`` with no other edit
(docs/architecture.md, "Where to add")."""

import jax
import numpy as np
import pytest
import xarray as xr

import mechppl as mp
from mechppl.app.identify import identify, make_filter
from mechppl.logs import RobotLog
from mechppl.models import Mechanism, Noise, World, get_type
from mechppl.models import registry as type_registry
from mechppl.studies import runner
from mechppl.studies.config import parse_config

NAME = "toy_type:RAIL"
TYPES = ("fixed", "free", NAME)
#: pushes along x and off it: on the rail a push off the axis leaves y at 0
TARGETS = np.array([[0.1, 0.0], [0.05, 0.1], [-0.1, -0.1], [0.0, 0.12], [0.12, 0.05]])


@pytest.fixture(scope="module")
def rail():
    kind = get_type(NAME)
    yield kind
    type_registry._TYPES.pop("toy-rail", None)


def test_identify_names_the_rail(rail):
    run = World(Mechanism(rail, ()), Noise(0.0, 0.005)).run(jax.random.key(0), TARGETS)
    log = RobotLog(TARGETS, np.asarray(run.observations, float))
    np.testing.assert_allclose(run.observations[:, 1], 0.0, atol=0.03)  # it stays on y = 0
    filt = make_filter("particle", types=TYPES, n_particles=200, noise=(0.02, 0.01))
    ident = identify(log, filt, replicates=2, check_top=0, progress=False)
    assert ident.types == ("fixed", "free", "toy-rail")
    assert ident.posterior[2] > 0.99, ident.posterior  # five pushes: neither fixed nor free


STUDY = f"""\
strategies = ["random"]

[study]
name = "rail"

[hypotheses]
types = ["fixed", "free", "{NAME}"]

[filter]
kind = "particle"
n_particles = 100
noise = "thesis-ch5"

[truth]
mechanisms = [{{ type = "{NAME}" }}]

[run]
trials = 2
steps = 4
batch_trials = 2
"""


def test_a_toml_study_runs_the_rail(rail, tmp_path):
    summary = runner.run_config_study(parse_config(STUDY), tmp_path / "s", progress=False)
    ds = xr.load_dataset(tmp_path / "s" / "results.nc", engine="h5netcdf")
    assert list(ds["hypothesis"].values) == ["fixed", "free", "toy-rail"]
    assert float(ds["p_true_type"].isel(step=-1).min()) > 0.9, summary


def test_the_identifier_runs_the_rail(rail):
    ident = mp.Identifier("particle", "random", seed=1, types=TYPES, n_particles=100)
    for target in TARGETS[:4]:
        ident.update(target, np.array([target[0], 0.0]))  # the handle went along the rail
    assert ident.posterior()["toy-rail"] > 0.99
