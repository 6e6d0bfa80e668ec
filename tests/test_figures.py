"""Figures: legends, titles, colourbar labels and text placement, checked on the matplotlib
objects after drawing (small synthetic inputs; no demo or study runs), and atomic saving."""

import types

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.legend import Legend  # noqa: E402

from mechppl.io import OutputPathError  # noqa: E402
from mechppl.models import get_instance  # noqa: E402

TOL = 1.0  # px


def _overlap(a, b, tol=TOL):
    return a.x0 < b.x1 - tol and b.x0 < a.x1 - tol and a.y0 < b.y1 - tol and b.y0 < a.y1 - tol


def _inside(inner, outer, tol=TOL):
    return (
        inner.x0 >= outer.x0 - tol
        and inner.x1 <= outer.x1 + tol
        and inner.y0 >= outer.y0 - tol
        and inner.y1 <= outer.y1 + tol
    )


def _axes(fig):
    return [a for a in fig.findobj(Axes) if a.get_visible() and a.axison]


def _legends(fig):
    return [g for g in fig.findobj(Legend) if g.get_visible()]


def check_layout(fig):
    """The layout rules every figure of the package keeps; returns the drawn axes."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    axes = _axes(fig)
    fbox = fig.bbox
    # legends: labels unique, clear of every axes, inside the figure
    for leg in _legends(fig):
        labels = [t.get_text() for t in leg.get_texts()]
        assert len(labels) == len(set(labels)), f"duplicate legend labels {labels}"
        lbox = leg.get_window_extent(r)
        for ax in axes:
            assert not _overlap(lbox, ax.bbox), f"legend {labels} overlaps axes {ax.get_title()!r}"
        assert _inside(lbox, fbox), f"legend {labels} outside the figure"
    # titles distinct
    titles = [
        t for ax in axes for t in (ax.get_title(loc=k) for k in ("left", "center", "right")) if t
    ]
    assert len(titles) == len(set(titles)), f"repeated titles {titles}"
    # no two axes (with their tick labels, labels and legends) overlap; all inside the figure
    tight = {ax: ax.get_tightbbox(r) for ax in axes}
    for i, a in enumerate(axes):
        assert _inside(tight[a], fbox), f"axes {a.get_title()!r} runs outside the figure"
        for b in axes[i + 1 :]:
            assert not _overlap(tight[a], tight[b]), (
                f"axes {a.get_title()!r} and {b.get_title()!r} overlap"
            )
    # colourbar labels clear of every other axes
    for cax in axes:
        cb = getattr(cax, "_colorbar", None)
        if cb is None:
            continue
        label = cax.yaxis.label if cb.orientation == "vertical" else cax.xaxis.label
        assert label.get_text()
        lb = label.get_window_extent(r)
        for ax in axes:
            if ax is not cax:
                assert not _overlap(lb, tight[ax]), (
                    f"colourbar label {label.get_text()!r} runs into {ax.get_title()!r}"
                )
    # text: annotations inside their axes, figure texts inside the figure
    for ax in axes:
        for t in ax.texts:
            if t.get_visible() and t.get_text().strip():
                assert _inside(t.get_window_extent(r), ax.bbox), (
                    f"text {t.get_text()!r} crosses the edge of {ax.get_title()!r}"
                )
    for t in list(fig.texts) + [t for sf in fig.subfigs for t in sf.texts]:
        if t.get_visible() and t.get_text().strip():
            assert _inside(t.get_window_extent(r), fbox), f"text {t.get_text()!r} clipped"
    return axes


def _labels(ax):
    leg = ax.get_legend()
    assert leg is not None, f"no legend on {ax.get_title()!r}"
    return [t.get_text() for t in leg.get_texts()]


# ------------------------------------------------------------------------ demos, metric
def test_demo_figure_legends_outside():
    from mechppl.studies.demo import demo_figure

    true = get_instance("table-3.3/latch-2-1")
    names = ["free", "fixed", "latch-2-1"]
    targets = np.array([[0.12, -0.12], [0.12, 0.0], [0.0, 0.12]])
    obs = targets * 0.8
    handles = np.vstack([np.zeros(2), obs])
    posts = np.array([[1 / 3] * 3, [0.3, 0.3, 0.4], [0.2, 0.2, 0.6], [0.1, 0.1, 0.8]])
    fig = demo_figure(true, targets, obs, handles, posts, names)
    ax0, ax1 = check_layout(fig)
    assert {"true: handle", "observations", "targets", "true: catch"} <= set(_labels(ax0))
    assert _labels(ax1) == names


def test_particle_demo_figure_one_catch_label_each():
    from mechppl.studies.particle_demo import particle_demo_figure

    true = get_instance("table-3.3/latch-1-2")
    est = get_instance("table-3.3/latch-1-1")
    names = ("free", "fixed", "latch-1")
    rows = [(np.array([0.2, 0.3, 0.5]), np.array([0.1, 0.2, 0.4]), np.array([0.3, 0.4, 0.6]))] * 3
    targets = np.array([[0.0, 0.12], [0.12, 0.12], [0.12, 0.0]])
    fig = particle_demo_figure(true, est, names, rows, targets, targets * 0.9)
    a0, a1 = check_layout(fig)
    labels = _labels(a1)
    assert "true: catch" in labels and "estimate: catch" in labels
    assert "observations" in labels and "workspace" in labels
    assert _labels(a0) == list(names)


def test_plot_actuation_standalone(tmp_path):
    from mechppl.metric import plot_actuation

    fig = plot_actuation(
        get_instance("table-3.3/latch-1-1"),
        get_instance("table-3.3/latch-1-2"),
        path=tmp_path / "act.png",
    )
    try:
        (ax,) = check_layout(fig)
        assert len(_labels(ax)) >= 6
        assert (tmp_path / "act.png").stat().st_size > 1000
    finally:
        plt.close(fig)


def test_plotting_errors_are_not_swallowed(monkeypatch):
    """A failing drawing helper is an error, not a silent fallback drawing."""
    import mechppl.plotting
    from mechppl.metric import plot_actuation
    from mechppl.studies.demo import demo_figure

    def broken(*a, **k):
        raise RuntimeError("broken helper")

    monkeypatch.setattr(mechppl.plotting, "draw_mechanism", broken)
    m = get_instance("table-3.3/fixed")
    with pytest.raises(RuntimeError, match="broken helper"):
        plot_actuation(m, m)
    with pytest.raises(RuntimeError, match="broken helper"):
        demo_figure(
            m, np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((2, 2)), np.full((2, 1), 1.0), ["fixed"]
        )
    plt.close("all")


# ------------------------------------------------------------------------ chapter 4
def test_posterior_maps_titles_and_colourbars():
    from mechppl import analysis as A
    from mechppl.analysis import figures as F

    fig = F.posterior_maps_figure(
        [
            (A.occam_models(), A.Gaussian(cov=np.eye(2))),
            (A.occam_models(), A.Disc(0.5)),
            (A.projection_models(), A.Disc(0.5)),
        ],
        n=21,
    )
    try:
        axes = check_layout(fig)
        cbars = [a for a in axes if getattr(a, "_colorbar", None) is not None]
        assert len(cbars) == 3 and len(axes) == 6
    finally:
        plt.close(fig)


def test_model_panels_and_hinge_figure():
    from mechppl import analysis as A
    from mechppl.analysis import figures as F

    figs = [
        F.occam_figure((0.1, 0.1)),
        F.projection_figure((0.75, 0.75)),
        F.hinge_figure(A.hinge_example(cells=360)),
    ]
    try:
        for fig in figs:
            check_layout(fig)
        hinge = figs[2]
        ax1 = hinge.axes[0]
        masses = [t for t in ax1.texts if t.get_text().startswith("mass")]
        assert len(masses) == 2  # one label per mode, each inside the axes
        assert _labels(hinge.axes[1])
    finally:
        for fig in figs:
            plt.close(fig)


# ------------------------------------------------------------------------ studies
def synthetic_dataset(name="thesis-3.6", trials=2, steps=3, seed=0):
    """A results dataset of the one schema from random batches (no filter run)."""
    from mechppl.studies.config import BuiltStudy, load_config
    from mechppl.studies.dataset import to_dataset
    from mechppl.studies.runner import Batch
    from mechppl.studies.thesis import STUDIES

    spec = STUDIES[name]
    cfg, text = load_config(f"{name}.toml")
    cfg = cfg.model_copy(update={"run": cfg.run.model_copy(update={"trials": trials})})
    P = H = len(spec.pairs)
    A, T = 8, steps
    rng = np.random.default_rng(seed)
    names = tuple(m.name for m in spec.pairs)
    built = BuiltStudy(
        cfg, None, names, tuple(m.kind.name for m in spec.pairs), spec.pairs, names,
        tuple(range(P)), (), types.SimpleNamespace(sigma_trans=0.0, sigma_obs=0.01), None,
    )  # fmt: skip
    results = {}
    for si, _ in enumerate(spec.strategies):
        logits = rng.normal(size=(P, trials, T + 1, H))
        logits[..., 0, :] = 0.0
        post = np.exp(logits) / np.exp(logits).sum(-1, keepdims=True)
        results[Batch(si, 0, trials)] = {
            "action": rng.integers(0, A, (P, trials, T)),
            "targets": rng.uniform(-0.15, 0.15, (P, trials, T, 2)),
            "valid": rng.random((P, trials, T, A)) > 0.2,
            "observations": rng.normal(size=(P, trials, T, 2)),
            "true_handles": rng.normal(size=(P, trials, T, 2)),
            "posterior": post,
            "log_evidence": np.log(post),
        }
    return to_dataset(cfg, built, results, config_text=text, version="0")


@pytest.mark.parametrize("name", ["thesis-3.6", "thesis-3.5"])
def test_strategies_figure(name):
    from mechppl.studies.thesis import strategies_figure

    ds = synthetic_dataset(name)
    fig = strategies_figure(ds)
    axes = check_layout(fig)
    S = ds.sizes["strategy"]
    assert len(axes) == 1 + S + 1  # curves, one panel per strategy, colourbar
    curves = next(a for a in axes if a.get_legend() is not None)
    labels = _labels(curves)
    assert [str(s) for s in ds.strategy.values] == labels[:S]
    assert {"P(true pair)", "P(MAP pair)"} <= set(labels)
    # the plotted means are the dataset's
    lines = [ln for ln in curves.get_lines() if len(ln.get_xdata())]
    np.testing.assert_allclose(
        lines[0].get_ydata(), ds.p_true.isel(strategy=0).values.reshape(-1, 4).mean(0)
    )


def test_posterior_figure():
    from mechppl.studies.figures import posterior_figure

    ds = synthetic_dataset()
    fig = posterior_figure(ds, "racing")
    axes = check_layout(fig)
    assert len(axes) == ds.sizes["true_mechanism"]
    (leg,) = fig.legends
    assert len(leg.get_texts()) == ds.sizes["hypothesis"]


# ------------------------------------------------------------------------ saving
def _figure():
    from mechppl.plotting import new_figure

    fig = new_figure((2, 2))
    fig.subplots().plot([0, 1], [0, 1])
    return fig


def test_save_figure_format_from_suffix(tmp_path):
    from mechppl.plotting import save_figure

    assert save_figure(_figure(), tmp_path / "a.pdf").read_bytes()[:4] == b"%PDF"
    assert save_figure(_figure(), tmp_path / "a.svg").read_bytes().lstrip()[:5] in (
        b"<?xml",
        b"<svg ",
    )
    assert save_figure(_figure(), tmp_path / "noext").read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.pdf", "a.svg", "noext"]
    with pytest.raises(OutputPathError, match="unknown image format"):
        save_figure(_figure(), tmp_path / "a.docx")
    assert not (tmp_path / "a.docx").exists()


def test_save_figure_failure_leaves_no_partial_file(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from mechppl.plotting import save_figure

    real = Figure.savefig

    def half(self, fname, **kw):
        with open(fname, "wb") as fh:
            fh.write(b"\x89PNG partial")
        raise OSError("disk full")

    path = tmp_path / "fig.png"
    monkeypatch.setattr(Figure, "savefig", half)
    with pytest.raises(OSError, match="disk full"):
        save_figure(_figure(), path)
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(Figure, "savefig", real)
    save_figure(_figure(), path)
    good = path.read_bytes()
    monkeypatch.setattr(Figure, "savefig", half)
    with pytest.raises(OSError, match="disk full"):
        save_figure(_figure(), path)
    assert path.read_bytes() == good and [p.name for p in tmp_path.iterdir()] == ["fig.png"]
