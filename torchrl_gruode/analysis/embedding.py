"""2-D views of contexts: a UMAP (or PCA) projection of z_t, and the latent figure (Fig. 3).

Examples:
    >>> z = np.random.default_rng(0).normal(size=(50, 4))
    >>> project(z, method="pca").shape
    (50, 2)
"""

from __future__ import annotations

import inspect
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["latent_figure", "project", "subsample"]


def subsample(n: int, max_points: int, seed: int = 0) -> np.ndarray:
    """Sorted indices of at most ``max_points`` of ``n`` rows, a seeded draw without replacement.

    Examples:
        >>> subsample(5, 10).tolist(), len(subsample(1000, 10, seed=1))
        ([0, 1, 2, 3, 4], 10)
    """
    if n <= max_points:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, max_points, replace=False))


def project(
    z: np.ndarray, *, method: str = "umap", seed: int = 0, **umap_kwargs: Any
) -> np.ndarray:
    """A 2-D projection of ``z [N, C]``: UMAP (``umap-learn``, seeded) or ``pca``.

    ``umap_kwargs`` go to ``umap.UMAP`` (``n_neighbors`` is capped at ``len(z) - 1``;
    None values mean the library's default; keys the installed version does not know are
    dropped with a warning).

    Examples:
        >>> z = np.random.default_rng(0).normal(size=(40, 3))
        >>> project(z, method="pca").shape  # method="umap": tests/recipes/test_latent.py
        (40, 2)
        >>> project(z, method="tsne")
        Traceback (most recent call last):
        ...
        ValueError: projection must be 'umap' or 'pca', got 'tsne'
    """
    z = np.asarray(z, dtype=np.float64)
    if method == "pca":
        centred = z - z.mean(0)
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        out = centred @ vt[:2].T
        return np.pad(out, ((0, 0), (0, 2 - out.shape[1])))
    if method != "umap":
        raise ValueError(f"projection must be 'umap' or 'pca', got {method!r}")
    try:
        import umap
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError("projection=umap needs umap-learn: pip install -e '.[plot]'") from err
    known = inspect.signature(umap.UMAP).parameters
    kwargs = {k: v for k, v in umap_kwargs.items() if v is not None}
    for key in [k for k in kwargs if k not in known]:
        warnings.warn(f"umap.UMAP has no option {key!r} in this version; ignored", stacklevel=2)
        kwargs.pop(key)
    kwargs["n_neighbors"] = int(min(kwargs.get("n_neighbors", 15), len(z) - 1))
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*n_jobs value.*")
        return umap.UMAP(n_components=2, random_state=seed, **kwargs).fit_transform(z)


def latent_figure(
    embedding: np.ndarray,
    hidden: np.ndarray,
    names: Sequence[str],
    result: Mapping[str, Any],
    y_all: np.ndarray,
    *,
    title: str = "",
    projection: str = "umap",
    color_scale: str = "linear",
    controls: Mapping[str, Sequence[float]] | None = None,
):
    """Per hidden quantity: the projection coloured by it (top), the probe on held-out steps.

    Args:
        embedding: ``[M, 2]`` projected contexts; hidden: ``[M, K]`` their quantities.
        names: the K quantity names.
        result: :func:`~torchrl_gruode.analysis.probe.probe`'s output on all N rows;
            y_all: ``[N, K]`` the targets.

    Keyword Args:
        title: the figure's title; projection: its name, for the panel titles.
        color_scale: ``"linear"`` or ``"symlog"`` (the paper colours by the logarithm of
            the quantity; symlog is linear near 0 and logarithmic beyond, for signed values).
        controls: control name -> R² per quantity, written under each probe panel.

    Returns:
        A ``matplotlib.figure.Figure`` (2 x K axes plus colour bars).

    Examples:
        >>> from torchrl_gruode.analysis.probe import probe
        >>> rng = np.random.default_rng(0)
        >>> z = rng.normal(size=(60, 3)); y = z[:, :1]; ep = np.repeat(np.arange(3), 20)
        >>> fig = latent_figure(z[:, :2], y, ["q"], probe(z, y, ep), y, color_scale="symlog",
        ...                     controls={"o_t": [0.1]})
        >>> fig.axes[0].get_title()
        'UMAP of z_t, coloured by q'
    """
    from matplotlib.colors import Normalize, SymLogNorm
    from matplotlib.figure import Figure

    if color_scale not in ("linear", "symlog"):
        raise ValueError(f"color_scale must be 'linear' or 'symlog', got {color_scale!r}")
    k = len(names)
    fig = Figure(figsize=(4.4 * k, 7.6))
    axes = fig.subplots(2, k, squeeze=False)
    test = np.asarray(result["test_mask"])
    from torchrl_gruode.analysis.probe import quantity_label

    for j, raw in enumerate(names):
        name = quantity_label(raw)
        ax = axes[0, j]
        values = hidden[:, j]
        if color_scale == "symlog":
            scale = float(np.percentile(np.abs(values), 10)) or 1e-3
            norm = SymLogNorm(linthresh=scale, vmin=values.min(), vmax=values.max())
        else:
            norm = Normalize(vmin=values.min(), vmax=values.max())
        sc = ax.scatter(embedding[:, 0], embedding[:, 1], c=values, s=4, cmap="viridis", norm=norm)
        fig.colorbar(sc, ax=ax, label=f"{name} ({color_scale} colour scale)")
        ax.set_title(f"{projection.upper()} of z_t, coloured by {name}")
        ax.set_xticks([])
        ax.set_yticks([])
        ax = axes[1, j]
        truth, pred = y_all[test, j], result["prediction"][test, j]
        ax.scatter(truth, pred, s=3, alpha=0.5)
        lims = [float(min(truth.min(), pred.min())), float(max(truth.max(), pred.max()))]
        ax.plot(lims, lims, color="k", lw=0.8)
        ax.set_xlabel(f"true {name}")
        ax.set_ylabel("probe prediction (held-out episodes)")
        ax.set_title(f"ridge probe of z_t: R² = {result['r2'][j]:.3f}")
        if controls:
            text = "\n".join(f"{c}: R² = {r2[j]:.3f}" for c, r2 in controls.items())
            ax.text(0.02, 0.98, "controls\n" + text, transform=ax.transAxes, va="top",
                    fontsize=7, family="monospace")  # fmt: skip
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig
