"""The host loop (a world stepped outside jit), the CLI's --world physics, the robot study."""

import json

import jax
import numpy as np
import pytest

from mechppl import cli
from mechppl.inference.smc import ParticleBank
from mechppl.models import INSTANCES, Noise, World
from mechppl.physics import PhysicsWorld
from mechppl.simulation.host_loop import run_host_loop, run_host_loops
from mechppl.simulation.loop import make_closed_loop


@pytest.fixture(scope="module")
def bank():
    return ParticleBank(types=("fixed", "prismatic"), n_particles=32, noise=(0.05, 0.01))


@pytest.mark.slow
def test_host_loop_is_the_jitted_loop_on_a_kinematic_world(bank):
    """Same keys, same actions and observations as make_closed_loop (kinematic world), and
    the batched host loop's run i is the single run with keys[i]."""
    world = World(INSTANCES["table-3.2/prismatic"], noise=Noise(0.01, 0.01))
    key = jax.random.PRNGKey(4)
    _, rec = run_host_loop(bank, world, key, steps=3, strategy="random")
    ref = jax.jit(
        make_closed_loop(bank, [world], strategy="random", action_set="relative", steps=3)
    )(key, 0)
    np.testing.assert_array_equal(rec.action, np.asarray(ref.action))
    np.testing.assert_allclose(rec.observations, np.asarray(ref.observations), atol=1e-6)
    np.testing.assert_allclose(rec.posterior, np.asarray(ref.posterior), atol=1e-5)
    keys = jax.random.split(key, 2)
    _, recs = run_host_loops(bank, [world, world], keys, steps=3)
    _, one = run_host_loop(bank, world, keys[1], steps=3)
    np.testing.assert_allclose(recs.observations[1], one.observations, atol=1e-6)
    np.testing.assert_allclose(recs.posterior[1], one.posterior, atol=1e-5)


@pytest.mark.slow
def test_host_loop_drives_the_physics_world(bank):
    world = PhysicsWorld(INSTANCES["table-3.2/prismatic"], noise=Noise(0.0, 0.01))
    state, rec = run_host_loop(bank, world, jax.random.PRNGKey(0), steps=4)
    assert rec.posterior.shape == (5, 2) and rec.observations.shape == (4, 2)
    # the true handle stays on the drawer's axis (phi = pi/4), the observation near it
    h = rec.true_handles
    np.testing.assert_allclose(h[:, 0], h[:, 1], atol=1e-3)
    assert np.abs(rec.observations - h).max() < 0.05
    assert rec.posterior[-1, 1] > 0.9  # prismatic


def test_cli_simulate_world_physics(tmp_path, capsys):
    out = tmp_path / "run.json"
    code = cli.main(
        [
            "simulate",
            "table-3.2/latch-2",
            "--targets=0.12,-0.12;0.12,0.12;-0.12,0.12",
            "--world",
            "physics",
            "--json",
            str(out),
        ]
    )
    assert code == 0
    data = json.loads(out.read_text())
    np.testing.assert_allclose(data["true_handles"][-1], [0.02, 0.0], atol=3e-3)
    assert "MuJoCo physics world" in capsys.readouterr().out
    for argv, msg in (
        (["demo", "--world", "physics", "--filter", "particle"], "--filter grid"),
        (["study", "thesis-3.6", "--world", "physics"], "thesis-5.4-robot"),
        (["study", "thesis-5.4-robot", "--k", "3"], "--k is not an option"),
        (["simulate", "table-3.2/free", "--targets", "eval24", "--world", "bullet"], "invalid"),
    ):
        assert cli.main(argv) == 2
        assert msg in capsys.readouterr().err


@pytest.mark.slow
def test_robot_study_runs_and_writes_its_tables(tmp_path):
    code = cli.main(
        [
            "study",
            "thesis-5.4-robot",
            "--trials",
            "1",
            "--steps",
            "3",
            "--particles",
            "64",
            "--out",
            str(tmp_path),
            "--quiet",
        ]
    )
    assert code == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert set(s["strategies"]) == {"random", "racing"}
    by = s["strategies"]["random"]["by_type"]
    assert (
        by["fixed"]["error_all_cm"][0] == pytest.approx(0.0, abs=1e-6)
        or by["fixed"]["misclassified"] == 1
    )
    assert "Table 5.5" in (tmp_path / "table.md").read_text()


@pytest.mark.slow
def test_demo_world_physics_identifies_the_latch(tmp_path):
    from mechppl.studies.demo import run_demo

    r = run_demo(
        instance="table-3.3/latch-2-1", world="physics", out=str(tmp_path / "d.png"), verbose=False
    )
    assert r["correct"] and r["posterior"].max() > 0.5
