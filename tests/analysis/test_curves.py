"""analysis.curves: panels, band clipping, stable colours, words and reference points."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.collections import PolyCollection

from torchrl_gruode.analysis import curves as C
from torchrl_gruode.analysis import load_runs, summarize, write_fake_run

FRAMES = [1000 * i for i in range(1, 11)]


def fake_runs(root, tasks, variants, seeds=3, near=None):
    rng = np.random.default_rng(0)
    for task in tasks:
        for variant in variants:
            for seed in range(seeds):
                base = near if near is not None else (500.0 if "Cart" in task else -500.0)
                returns = np.clip(base + rng.normal(0, 150, len(FRAMES)), 0 if "Cart" in task
                                  else -3000, 1000 if "Cart" in task else 0)  # fmt: skip
                write_fake_run(root / task / variant / f"seed{seed}", task=task,
                               encoder=variant, seed=seed, frames=FRAMES,
                               returns=returns.tolist())  # fmt: skip
    return load_runs(root)


def bands(ax):
    return [c for c in ax.collections if isinstance(c, PolyCollection)]


def test_one_panel_per_task_in_the_papers_order_and_a_file_written(tmp_path):
    tasks = ["CartPole-V", "Pendulum-V", "CartPole-P", "Pendulum-P", "Pendulum-V-irregular"]
    runs = fake_runs(tmp_path / "runs", tasks, ["gru", "mlp"])
    fig = C.curves_figure(runs)
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert len(panels) == len(fig.axes) == len(tasks)  # no empty panel
    assert [ax.get_title() for ax in panels] == [
        "Pendulum-P", "Pendulum-V", "Pendulum-V-irregular", "CartPole-P", "CartPole-V",
    ]  # fmt: skip
    paths = C.save_figure(fig, tmp_path / "out", "curves")
    assert paths[0].read_bytes()[:4] == b"\x89PNG" and paths[1].read_bytes()[:4] == b"%PDF"
    for ax in panels:  # per variant: 3 seed lines and a mean, and one band
        assert len(ax.lines) == 2 * 4 and len(bands(ax)) == 2


def test_band_is_clipped_to_the_tasks_return_range(tmp_path):
    runs = fake_runs(tmp_path, ["CartPole-V"], ["gru"], seeds=4, near=990.0)
    fig = C.curves_figure(runs)
    (band,) = bands(fig.axes[0])
    ys = np.concatenate([p.vertices[:, 1] for p in band.get_paths()])
    assert ys.max() <= 1000.0 and ys.min() >= 0.0
    fig = C.curves_figure(runs, clip={"CartPole-V": (0.0, 900.0)})
    ys = np.concatenate([p.vertices[:, 1] for p in bands(fig.axes[0])[0].get_paths()])
    assert ys.max() <= 900.0
    assert C.return_range("CartPole-V") == (0.0, 1000.0)
    assert C.return_range("Pendulum-V")[1] == 0.0
    assert C.return_range("Pendulum-V")[0] == pytest.approx(-200 * (np.pi**2 + 6.4 + 0.004))


def test_colours_are_stable_across_figures_and_labels_are_words(tmp_path):
    a = fake_runs(tmp_path / "a", ["Pendulum-V"], ["gruode", "gru", "mlp"])
    b = fake_runs(tmp_path / "b", ["Pendulum-P"], ["mlp", "gruode"])
    colour = {}
    for fig in (C.curves_figure(a), C.curves_figure(b)):
        legend = fig.legends[0]
        for text, handle in zip(legend.get_texts(), legend.legend_handles):
            colour.setdefault(text.get_text().split(" (")[0], set()).add(handle.get_color())
    assert colour == {"GRU-ODE": {C.PALETTE["gruode"]}, "GRU": {C.PALETTE["gru"]},
                      "memoryless MLP": {C.PALETTE["mlp"]}}  # fmt: skip
    assert len(set(C.PALETTE[v] for v in ("gruode", "gruode+dt", "gru", "gru+dt", "lstm",
                                          "mlp"))) == 6  # fmt: skip
    unknown = [C.variant_color(v) for v in ("x y=1", "x y=2")]
    assert unknown == [C.variant_color(v) for v in ("x y=1", "x y=2")]


def test_reference_points_are_markers_with_a_legend_entry(tmp_path):
    runs = fake_runs(tmp_path, ["Pendulum-V"], ["gru"])
    ref = {
        "task": "Pendulum-V",
        "frames": [2000, 9000, 12000, 31000],
        "returns": [-1689.0, -172.0, -139.0, -183.5],
        "label": "LSTM-TD3 (published)",
    }
    fig = C.curves_figure(runs, reference=[ref])
    markers = [ln for ln in fig.axes[0].lines if ln.get_linestyle() == "None"]
    assert len(markers) == 1
    np.testing.assert_array_equal(markers[0].get_xdata(), ref["frames"])
    np.testing.assert_array_equal(markers[0].get_ydata(), ref["returns"])
    assert "LSTM-TD3 (published)" in [t.get_text() for t in fig.legends[0].get_texts()]
    with pytest.warns(UserWarning, match="no panel for task 'CartPole-V'"):
        C.curves_figure(runs, reference=[{**ref, "task": "CartPole-V"}])


def test_reference_levels_are_dashed_lines_across_their_panel(tmp_path):
    runs = fake_runs(tmp_path, ["Pendulum-V", "CartPole-V"], ["gru"])
    refs = [{"task": "CartPole-V", "level": 400.0, "label": "Oracle, paper"},
            {"task": "CartPole-V", "level": 20.0, "label": "Markovian, paper", "color": "gray"}]  # fmt: skip
    fig = C.curves_figure(runs, reference=refs)
    pendulum, cartpole = fig.axes
    dashed = [ln for ln in cartpole.lines if ln.get_linestyle() == "--"]
    assert [list(ln.get_ydata()) for ln in dashed] == [[400.0, 400.0], [20.0, 20.0]]
    assert all(list(ln.get_xdata()) == [0, 1] for ln in dashed)  # axes coordinates: the full width
    assert not [ln for ln in pendulum.lines if ln.get_linestyle() == "--"]
    texts = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "Oracle, paper" in texts and "Markovian, paper" in texts


def test_bars_one_panel_per_task_with_the_seeds_as_dots(tmp_path):
    runs = fake_runs(tmp_path, ["Pendulum-V-irregular", "CartPole-V-irregular"], ["gruode", "gru"])
    summary = summarize(runs)
    fig = C.bars_figure(summary)
    assert [ax.get_title() for ax in fig.axes] == ["Pendulum-V-irregular", "CartPole-V-irregular"]
    heights = [p.get_height() for p in fig.axes[0].patches]
    assert heights == pytest.approx([summary["Pendulum-V-irregular", v]["final"]["mean"]
                                     for v in ("gruode", "gru")])  # fmt: skip
    with pytest.raises(ValueError, match="metric must be one of"):
        C.bars_figure(summary, metric="median")


@pytest.mark.parametrize("tasks", [["Pendulum-V"], ["Pendulum-V", "Pendulum-P", "CartPole-V", "CartPole-P"]])
def test_the_legend_fits_the_figure_below_the_panels(tmp_path, tasks):
    """Long labels on one panel once made the legend three times the panel's width; it now
    stays inside the figure and under every panel (its title and axis labels included)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    variants = ["gruode-td3", "gru-td3", "lstm-td3", "peer_lstm-td3"]
    runs = fake_runs(tmp_path, tasks, variants, seeds=2)
    names = {v: f"{v}, a label as long as the peer figure's (HEAD, v1)" for v in variants}
    ref = {"task": "Pendulum-V", "frames": [2000], "returns": [-1689.0], "label": "published"}
    fig = C.curves_figure(runs, names=names, reference=[ref])
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    legend = fig.legends[0].get_window_extent(renderer)
    assert legend.x0 >= 0 and legend.x1 <= fig.bbox.width and legend.y0 >= 0
    assert all(legend.y1 <= ax.get_tightbbox(renderer).y0 + 1 for ax in fig.axes)
    assert len({C.variant_color(v) for v in variants}) == len(variants)


def test_every_named_variant_has_a_colour_of_its_own():
    from torchrl_gruode.analysis.curves import PALETTE, _colors

    assert len(set(PALETTE.values())) == len(PALETTE)  # one colour per variant, across figures
    # a variant with config keys keeps its encoder's colour unless the figure has the encoder
    pair = _colors(["gruode loss.target_encoders=True", "gruode loss.target_encoders=False"])
    assert pair["gruode loss.target_encoders=True"] == PALETTE["gruode"]
    assert pair["gruode loss.target_encoders=False"] != PALETTE["gruode"]
    assert _colors(["gruode", "gruode precision=bf16"])["gruode precision=bf16"] != PALETTE["gruode"]
