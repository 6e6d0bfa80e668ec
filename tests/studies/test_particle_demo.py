"""``mechppl demo --filter particle`` (SPEC §5): runs, prints error bars, saves a figure."""

import matplotlib

matplotlib.use("Agg")

import pytest  # noqa: E402

from mechppl.studies.particle_demo import run_particle_demo  # noqa: E402


def test_particle_demo_runs(tmp_path, capsys):
    out = tmp_path / "demo.png"
    rc = run_particle_demo(
        instance="table-3.3/prismatic-1",
        seed=0,
        steps=3,
        out=str(out),
        n_particles=300,
        replicates=2,
        types=("free", "fixed", "prismatic"),
    )
    assert rc == 0 and out.stat().st_size > 1000
    text = capsys.readouterr().out
    assert text.count("step ") >= 3 and "[" in text and "identified type" in text


def test_particle_demo_bad_input():
    with pytest.raises(ValueError, match="steps"):
        run_particle_demo(steps=0, out=None)
    with pytest.raises(ValueError, match="replicates"):
        run_particle_demo(steps=1, replicates=1, out=None)


def test_particle_demo_checks_figure_path_before_work(tmp_path, capsys):
    from mechppl.io import OutputPathError

    with pytest.raises(OutputPathError, match="unknown image format"):
        run_particle_demo(steps=1, out=str(tmp_path / "demo.txt"), n_particles=10)
    assert capsys.readouterr().out == "" and list(tmp_path.iterdir()) == []
