"""The benchmark report's figures, written as PNGs (matplotlib Agg, no pyplot global state).

Every map is a bool ``(H, W)`` array of the canonical 256 x 256 grid (row 0 at the top) and
every map panel carries the camera marker at the centre of
:data:`flatlands.grid.CAMERA_CELL`. Maps are coloured by :func:`map_image`, variance maps
``p (1 - p)`` with ``magma`` on ``[0, 0.25]``, and methods by :func:`method_colours`, which
gives a method the same colour in every figure of every report.

Every figure function takes the PNG ``path`` first and a ``dpi`` keyword (default
:data:`DEFAULT_DPI`), writes atomically through :func:`write_png` and returns the path.
Missing values (``None`` from JSON, ``""`` from CSV, NaN) are ignored where statistics are
drawn.
"""

from __future__ import annotations

import functools
import io
import math
import re
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_hex
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator, NullFormatter

from flatlands.files import atomic_write
from flatlands.grid import CAMERA_CELL, GRID_SIZE

Colour = tuple[float, float, float]
Record = Mapping[str, Any]

DEFAULT_DPI: int = 110
"""Resolution of the written PNGs (dots per inch)."""

PANEL_INCHES: float = 1.6
"""Side of one map panel in the map grids (inches)."""

FLOOR_COLOUR: Colour = (1.0, 1.0, 1.0)
"""Floor cells (F*, F_obs, a completion): white."""

NON_FLOOR_COLOUR: Colour = (0.15, 0.15, 0.15)
"""Valid non-floor cells (and, in the U view, every valid cell outside U): dark."""

INVALID_COLOUR: Colour = (0.55, 0.55, 0.55)
"""Cells outside V, when V is given: mid grey."""

UNOBSERVED_COLOUR: Colour = (0.55, 0.75, 0.95)
"""Unobserved cells U in the U view: light blue."""

CAMERA_COLOUR: str = "#ffd700"
"""Fill of the camera marker (an upward triangle with a black edge)."""

CAMERA_MARKER_SIZE: float = 9.0
"""Camera marker size in points."""

VARIANCE_CMAP: str = "magma"
"""Colormap of the per-cell variance maps."""

MAX_VARIANCE: float = 0.25
"""Largest per-cell variance ``p (1 - p)`` (at p = 0.5): the top of the colour scale."""

REGISTERED_METHODS: tuple[str, ...] = (
    "all_obstacle", "all_floor", "nn_propagation", "uniform_random", "unet", "pconv_unet",
    "lama", "lama_ensemble", "diffusion", "flow_matching", "fm_xattn", "fm_residual",
)
"""The built-in method names in registry order (:func:`flatlands.methods.method_classes`
lists the same names first; these own the first palette colours)."""

GROUP_COLOURS: dict[str, str] = {"ID": "#4c72b0", "OOD": "#dd8452"}
"""Colours of the in-distribution and out-of-distribution groups in the data figures."""

TIER_NAMES: tuple[str, ...] = ("easy", "learnable", "other")
"""Benchmark tiers of :func:`tier_counts` (anything but easy / learnable is ``other``)."""

GROUP_NAMES: tuple[str, ...] = ("ID", "OOD")

DEFAULT_RELIABILITY_BINS: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0)
"""Bin edges of r_cond in :func:`reliability_curve`."""

SWEEP_AXIS_LABELS: dict[str, str] = {"guidance": "guidance scale s", "steps": "sampler steps"}
"""x label of :func:`guidance_curve` per swept parameter."""


@dataclass(frozen=True)
class GalleryRow:
    """One observation of the qualitative grid.

    Attributes:
        obs_id: the row label.
        observed_floor: bool ``(H, W)`` F_obs.
        unobserved: bool ``(H, W)`` U.
        floor: bool ``(H, W)`` F* (ground truth).
        valid: bool ``(H, W)`` V.
        outputs: method label -> bool ``(H, W)``, the completion shown (a method may be absent).
    """

    obs_id: str
    observed_floor: np.ndarray
    unobserved: np.ndarray
    floor: np.ndarray
    valid: np.ndarray
    outputs: Mapping[str, np.ndarray]


# --- pure helpers ---------------------------------------------------------------------------


def map_image(cells: np.ndarray, valid: np.ndarray | None = None,
              view: str = "floor") -> np.ndarray:
    """Colour one map for display.

    Args:
        cells: bool ``(H, W)``: the floor (``view="floor"``: F*, F_obs or a completion) or U
            (``view="unobserved"``).
        valid: bool ``(H, W)`` V, or None (every cell valid).
        view: ``"floor"``: floor white, other cells dark; ``"unobserved"``: U light blue,
            other cells dark. Cells outside V are mid grey in both views.

    Returns:
        float64 ``(H, W, 3)`` RGB in ``[0, 1]``.
    """
    cells = np.asarray(cells, dtype=bool)
    if cells.ndim != 2:
        raise ValueError(f"a map must be 2-D, got shape {cells.shape}")
    if view not in ("floor", "unobserved"):
        raise ValueError(f"view must be 'floor' or 'unobserved', got {view!r}")
    image = np.empty((*cells.shape, 3), dtype=np.float64)
    image[...] = NON_FLOOR_COLOUR
    image[cells] = FLOOR_COLOUR if view == "floor" else UNOBSERVED_COLOUR
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.shape != cells.shape:
            raise ValueError(f"valid has shape {valid.shape}, the map {cells.shape}")
        image[~valid] = INVALID_COLOUR
    return image


def variance_map(samples: np.ndarray, unobserved: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Per-cell variance of K binary maps, shown on M_eval only.

    Args:
        samples: bool ``(K, H, W)``, K >= 1.
        unobserved, valid: bool ``(H, W)`` U and V.

    Returns:
        float64 ``(H, W)``: ``p (1 - p)`` with p the fraction of samples saying floor, on
        ``U & V``; 0 elsewhere. Values lie in ``[0, 0.25]``.
    """
    samples = np.asarray(samples, dtype=bool)
    if samples.ndim != 3 or len(samples) < 1:
        raise ValueError(f"samples must be (K, H, W) with K >= 1, got shape {samples.shape}")
    region = np.asarray(unobserved, dtype=bool) & np.asarray(valid, dtype=bool)
    if region.shape != samples.shape[1:]:
        raise ValueError(f"U / V have shape {region.shape}, the samples {samples.shape[1:]}")
    p = samples.mean(axis=0, dtype=np.float64)
    return np.where(region, p * (1.0 - p), 0.0)


def base_name(label: str) -> str:
    """The method name of a row label: the label up to its first space, ``[`` or ``(``
    (``"fm_xattn (ema) [steps 25]"`` -> ``"fm_xattn"``)."""
    head = re.split(r"[ \[(]", label.strip(), maxsplit=1)[0]
    return head or label.strip()


@functools.cache
def _palette() -> tuple[str, ...]:
    """Hex colours in assignment order: tab10 (the dark half of tab20), the light half of
    tab20, then tab20b and tab20c; the same list in every process."""
    tab20 = colormaps["tab20"].colors
    colours = [*tab20[0::2], *tab20[1::2], *colormaps["tab20b"].colors,
               *colormaps["tab20c"].colors]
    return tuple(dict.fromkeys(to_hex(colour) for colour in colours))


@functools.cache
def _registered_names() -> tuple[str, ...]:
    """Registered method names, registry order (built-ins first, always the same order)."""
    from flatlands.methods import method_classes  # loads the methods' modules (torch)

    names = list(REGISTERED_METHODS)
    names += [name for name in method_classes() if name not in names]
    return tuple(names)


def method_colours(labels: Sequence[str]) -> dict[str, str]:
    """A stable colour per method name.

    Registered names own fixed palette slots in registry order, so a method has the same
    colour in every figure and report whatever else is shown; other names take the
    following slots by first appearance in ``labels`` (the palette repeats past 60).

    Args:
        labels: row labels such as ``"unet (unet)"``; labels of one base name
            (:func:`base_name`) share a colour.

    Returns:
        label -> hex colour ``"#rrggbb"``.
    """
    palette = _palette()
    slots = {name: index for index, name in enumerate(_registered_names())}
    colours: dict[str, str] = {}
    for label in labels:
        name = base_name(label)
        if name not in slots:
            slots[name] = len(slots)
        colours[label] = palette[slots[name] % len(palette)]
    return colours


def binned_mean(x: np.ndarray | Sequence[float], y: np.ndarray | Sequence[float],
                edges: Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean of ``y`` per bin of ``x``.

    Bins are ``[edges[i], edges[i + 1])``; values below the first edge fall in the first bin
    and values at or above the last edge in the last. Pairs with a non-finite x or y are
    ignored.

    Args:
        x, y: float arrays of one size (flattened).
        edges: B + 1 strictly increasing bin edges, B >= 1.

    Returns:
        ``(centres, means, counts)``: float64 ``(B,)`` bin midpoints, float64 ``(B,)`` means
        (NaN for an empty bin) and int64 ``(B,)`` numbers of pairs per bin.
    """
    edges = np.asarray(edges, dtype=np.float64)
    if edges.ndim != 1 or len(edges) < 2 or not np.all(np.diff(edges) > 0):
        raise ValueError(f"edges must be >= 2 strictly increasing values, got {edges.tolist()}")
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise ValueError(f"x and y differ in size: {x.size} vs {y.size}")
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    bins = len(edges) - 1
    index = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, bins - 1)
    counts = np.bincount(index, minlength=bins).astype(np.int64)
    sums = np.bincount(index, weights=y, minlength=bins)
    means = np.full(bins, np.nan)
    np.divide(sums, counts, out=means, where=counts > 0)
    return (edges[:-1] + edges[1:]) / 2.0, means, counts


def _number(value: Any) -> float:
    """A record's value as float: None (JSON) and "" (CSV) are NaN."""
    if value is None or (isinstance(value, str) and not value.strip()):
        return math.nan
    return float(value)


def _is_ood(record: Record) -> bool:
    value = record.get("ood", 0)
    if isinstance(value, str):
        return value.strip().lower() in ("1", "true", "yes", "ood")
    return bool(value)


def _tier(record: Record) -> str:
    tier = str(record.get("tier", "")).strip().lower()
    return tier if tier in TIER_NAMES[:-1] else "other"


def tier_counts(records: Sequence[Record]) -> dict[tuple[str, str], int]:
    """Observations per benchmark tier and group.

    Args:
        records: per-observation records with ``"tier"`` (``"easy"``, ``"learnable"``,
            anything else counts as ``"other"``) and ``"ood"`` (0 / 1).

    Returns:
        ``(tier, group) -> count`` for every tier of :data:`TIER_NAMES` and group
        ``"ID"`` / ``"OOD"`` (zeros included).
    """
    counts = {(tier, group): 0 for tier in TIER_NAMES for group in GROUP_NAMES}
    for record in records:
        counts[(_tier(record), "OOD" if _is_ood(record) else "ID")] += 1
    return counts


def _column(records: Sequence[Record], key: str) -> np.ndarray:
    return np.array([_number(record.get(key)) for record in records], dtype=np.float64)


def _stat(value: Any) -> tuple[float, float]:
    """``[mean, std]`` of a summary as floats (NaN for missing)."""
    if value is None:
        return math.nan, math.nan
    return _number(value[0]), _number(value[1])


# --- drawing helpers ------------------------------------------------------------------------


def write_png(fig: Figure, path: str | Path, dpi: int = DEFAULT_DPI) -> Path:
    """Render ``fig`` to PNG in memory and write it to ``path`` atomically."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    data = buffer.getvalue()
    return atomic_write(path, lambda stream: stream.write(data))


def _figure(width: float, height: float, dpi: int) -> Figure:
    figure = Figure(figsize=(width, height), dpi=dpi, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def _message_figure(path: str | Path, title: str, message: str, dpi: int) -> Path:
    """A one-panel figure that says why there is nothing to draw."""
    figure = _figure(5.0, 2.5, dpi)
    ax = figure.subplots()
    ax.text(0.5, 0.5, message, ha="center", va="center", fontsize=12, transform=ax.transAxes)
    ax.set_title(title)
    ax.set_xticks([])
    ax.set_yticks([])
    return write_png(figure, path, dpi)


def _wrap(label: str, width: int = 22) -> str:
    return textwrap.fill(label, width=width, break_long_words=True)


def _draw_camera(ax: Axes, shape: tuple[int, int] = (GRID_SIZE, GRID_SIZE)) -> None:
    """The camera marker at the centre of the camera cell, in imshow pixel coordinates
    (scaled to the map's size, so a pooled map still gets it in the right place)."""
    height, width = shape
    row, col = CAMERA_CELL
    x = (col + 0.5) * width / GRID_SIZE - 0.5
    y = (row + 0.5) * height / GRID_SIZE - 0.5
    ax.plot([x], [y], marker="^", markersize=CAMERA_MARKER_SIZE, color=CAMERA_COLOUR,
            markeredgecolor="black", markeredgewidth=0.8, linestyle="none")


def _bare(ax: Axes) -> None:
    ax.set_xticks([])
    ax.set_yticks([])


def _map_panel(ax: Axes, image: np.ndarray) -> None:
    ax.imshow(image, interpolation="nearest")
    _draw_camera(ax, image.shape[:2])
    _bare(ax)


def _variance_panel(figure: Figure, ax: Axes, variance: np.ndarray) -> None:
    shown = ax.imshow(variance, cmap=VARIANCE_CMAP, vmin=0.0, vmax=MAX_VARIANCE,
                      interpolation="nearest")
    _draw_camera(ax, variance.shape)
    _bare(ax)
    bar = figure.colorbar(shown, ax=ax, fraction=0.046, pad=0.03)
    bar.ax.tick_params(labelsize=6)


def _blank_panel(ax: Axes, text: str = "", colour: str = "black") -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", fontsize=8, color=colour,
            transform=ax.transAxes)
    _bare(ax)
    for spine in ax.spines.values():
        spine.set_visible(text == "n/a")


def _title(ax: Axes, text: str, colour: str = "black") -> None:
    ax.set_title(_wrap(text), fontsize=7, color=colour)


def _check_maps(where: str, *maps: np.ndarray) -> tuple[int, int]:
    shape = np.shape(maps[0])
    for array in maps:
        if np.ndim(array) != 2 or np.shape(array) != shape:
            raise ValueError(f"{where}: maps must be 2-D of one shape, got "
                             f"{[np.shape(a) for a in maps]}")
    return shape  # type: ignore[return-value]


def _stack(where: str, samples: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    samples = np.asarray(samples, dtype=bool)
    if samples.ndim != 3 or samples.shape[1:] != shape or len(samples) < 1:
        raise ValueError(f"{where}: samples must be (K, {shape[0]}, {shape[1]}) with K >= 1, "
                         f"got {samples.shape}")
    return samples


# --- 1. qualitative grid --------------------------------------------------------------------


def qualitative_grid(path: str | Path, rows: Sequence[GalleryRow], methods: Sequence[str],
                     *, dpi: int = DEFAULT_DPI) -> Path:
    """The qualitative gallery: one row per observation, columns F_obs, U, F*, then one
    completion per method (a panel "n/a" where a row lacks the method).

    Args:
        path: the PNG to write.
        rows: the observations (:class:`GalleryRow`).
        methods: method labels in column order (titles coloured by :func:`method_colours`).
    """
    title = "Qualitative completions (yellow triangle: camera)"
    if not rows:
        return _message_figure(path, title, "no observations", dpi)
    colours = method_colours(methods)
    columns = ["F_obs", "U", "F*", *methods]
    figure = _figure(PANEL_INCHES * len(columns) + 0.4, PANEL_INCHES * len(rows) + 0.6, dpi)
    axes = figure.subplots(len(rows), len(columns), squeeze=False)
    for r, row in enumerate(rows):
        _check_maps(row.obs_id, row.observed_floor, row.unobserved, row.floor, row.valid)
        panels = [map_image(row.observed_floor, row.valid),
                  map_image(row.unobserved, row.valid, view="unobserved"),
                  map_image(row.floor, row.valid)]
        for c, image in enumerate(panels):
            _map_panel(axes[r, c], image)
        for c, label in enumerate(methods, start=3):
            output = row.outputs.get(label)
            if output is None:
                _blank_panel(axes[r, c], "n/a")
            else:
                _check_maps(f"{row.obs_id} {label}", output, row.valid)
                _map_panel(axes[r, c], map_image(output, row.valid))
        axes[r, 0].set_ylabel(_wrap(row.obs_id, 18), fontsize=7)
    for c, label in enumerate(columns):
        _title(axes[0, c], label, colours.get(label, "black"))
    figure.suptitle(title, fontsize=9)
    return write_png(figure, path, dpi)


# --- 2. sample strip ------------------------------------------------------------------------


def sample_strip(path: str | Path, label: str,
                 rows: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray]],
                 colours: Mapping[str, str] | None = None, *, dpi: int = DEFAULT_DPI) -> Path:
    """One method's K samples per observation and their per-cell variance.

    Args:
        path: the PNG to write.
        label: the method label (the figure title).
        rows: ``(obs_id, samples, unobserved, valid)`` per observation: bool ``(K, H, W)``
            samples and bool ``(H, W)`` U and V.
        colours: label -> colour for the title (default :func:`method_colours`).
    """
    colour = (colours if colours is not None else method_colours([label])).get(label, "black")
    if not rows:
        return _message_figure(path, label, "no observations", dpi)
    checked = []
    for obs_id, samples, unobserved, valid in rows:
        shape = _check_maps(obs_id, unobserved, valid)
        checked.append((obs_id, _stack(obs_id, samples, shape), unobserved, valid))
    width = max(len(samples) for _, samples, _, _ in checked) + 1
    figure = _figure(PANEL_INCHES * width + 0.8, PANEL_INCHES * len(rows) + 0.6, dpi)
    axes = figure.subplots(len(rows), width, squeeze=False)
    for r, (obs_id, samples, unobserved, valid) in enumerate(checked):
        for k in range(width - 1):
            if k < len(samples):
                _map_panel(axes[r, k], map_image(samples[k], valid))
                _title(axes[r, k], f"sample {k + 1}")
            else:
                _blank_panel(axes[r, k])
        _variance_panel(figure, axes[r, -1], variance_map(samples, unobserved, valid))
        _title(axes[r, -1], "Var p(1-p) on U & V")
        axes[r, 0].set_ylabel(_wrap(obs_id, 18), fontsize=7)
    figure.suptitle(label, fontsize=9, color=colour)
    return write_png(figure, path, dpi)


# --- 3. reliability -------------------------------------------------------------------------


def reliability_curve(path: str | Path, records_by_method: Mapping[str, Sequence[Record]],
                      bins: Sequence[float] = DEFAULT_RELIABILITY_BINS, *,
                      dpi: int = DEFAULT_DPI) -> Path:
    """Mean UMR of the best-of-K sample per r_cond bin, one line per method, with the
    number of observations per bin as bars on a secondary axis.

    Args:
        path: the PNG to write.
        records_by_method: method label -> per-observation records with ``"r_cond"`` and
            ``"umr_best"`` (NaN / missing ignored).
        bins: r_cond bin edges (:func:`binned_mean`).
    """
    title = "UMR vs conditioning signal r_cond"
    if not records_by_method:
        return _message_figure(path, title, "no methods", dpi)
    edges = np.asarray(bins, dtype=np.float64)
    colours = method_colours(list(records_by_method))
    figure = _figure(7.0, 4.2, dpi)
    ax = figure.subplots()
    counts_ax = ax.twinx()
    widths = np.diff(edges)
    share = 0.8 / len(records_by_method)
    for m, (label, records) in enumerate(records_by_method.items()):
        centres, means, counts = binned_mean(_column(records, "r_cond"),
                                             _column(records, "umr_best"), edges)
        offset = edges[:-1] + widths * (0.1 + share * (m + 0.5))
        counts_ax.bar(offset, counts, width=widths * share, color=colours[label], alpha=0.25)
        ax.plot(centres, means, marker="o", color=colours[label], label=label)
    ax.set_zorder(counts_ax.get_zorder() + 1)  # lines above the count bars
    ax.patch.set_visible(False)
    ax.set_xticks(edges)
    ax.set_xlabel("r_cond = |F_obs| / |F*| (points at bin centres, ticks at bin edges)")
    ax.set_ylabel("mean UMR (best-of-K sample)")
    counts_ax.set_ylabel("observations per bin (bars)")
    counts_ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title(title)
    ax.legend(fontsize=7)
    return write_png(figure, path, dpi)


# --- 4. data histograms ---------------------------------------------------------------------


def _by_group(records: Sequence[Record], key: str) -> dict[str, np.ndarray]:
    values = _column(records, key)
    ood = np.array([_is_ood(record) for record in records], dtype=bool)
    return {"ID": values[~ood], "OOD": values[ood]}


def _stacked_hist(ax: Axes, groups: dict[str, np.ndarray], edges: np.ndarray) -> None:
    ax.hist([groups[g] for g in GROUP_NAMES], bins=edges, stacked=True,
            color=[GROUP_COLOURS[g] for g in GROUP_NAMES],
            label=[f"{g} (n = {len(groups[g])})" for g in GROUP_NAMES])
    ax.set_ylabel("observations")
    ax.legend(fontsize=8)


def data_histograms(path: str | Path, records: Sequence[Record], *,
                    dpi: int = DEFAULT_DPI) -> Path:
    """Histograms of floor prevalence (0..1, 20 bins) and difficulty D = (1 - r) / r (log
    bins), ID and OOD stacked.

    Args:
        path: the PNG to write.
        records: per-observation records with ``"ood"``, ``"floor_prevalence"`` and
            ``"difficulty"``. Non-finite values are left out (and counted in the title);
            D = 0 is drawn in the first bin.
    """
    figure = _figure(10.0, 3.8, dpi)
    prevalence_ax, difficulty_ax = figure.subplots(1, 2)
    prevalence = _by_group(records, "floor_prevalence")
    finite = {g: np.clip(v[np.isfinite(v)], 0.0, 1.0) for g, v in prevalence.items()}
    _stacked_hist(prevalence_ax, finite, np.linspace(0.0, 1.0, 21))
    prevalence_ax.set_xlabel("floor prevalence |F* & M_eval| / |M_eval|")
    prevalence_ax.set_title("Floor prevalence")

    difficulty = _by_group(records, "difficulty")
    kept = {g: v[np.isfinite(v) & (v >= 0)] for g, v in difficulty.items()}
    left_out = sum(len(v) for v in difficulty.values()) - sum(len(v) for v in kept.values())
    positive = np.concatenate([v[v > 0] for v in kept.values()])
    low = float(positive.min()) if positive.size else 0.1
    high = max(float(positive.max()) if positive.size else 10.0, low * 10.0)
    edges = np.geomspace(low, high, 21)
    _stacked_hist(difficulty_ax, {g: np.clip(v, low, high) for g, v in kept.items()}, edges)
    difficulty_ax.set_xscale("log")
    difficulty_ax.xaxis.set_minor_formatter(NullFormatter())  # minor labels collide
    difficulty_ax.set_xlabel("difficulty D = (1 - r_cond) / r_cond (log scale)")
    note = f" ({left_out} non-finite left out)" if left_out else ""
    difficulty_ax.set_title("Difficulty" + note)
    figure.suptitle(f"Data: {len(records)} observations")
    return write_png(figure, path, dpi)


# --- 5. tiers -------------------------------------------------------------------------------


def tier_proportions(path: str | Path, records: Sequence[Record], *,
                     dpi: int = DEFAULT_DPI) -> Path:
    """Share of observations per benchmark tier within the ID and OOD groups (bars), with
    the counts written on the bars (:func:`tier_counts`)."""
    counts = tier_counts(records)
    figure = _figure(6.0, 3.8, dpi)
    ax = figure.subplots()
    positions = np.arange(len(TIER_NAMES), dtype=np.float64)
    for g, group in enumerate(GROUP_NAMES):
        group_counts = np.array([counts[(tier, group)] for tier in TIER_NAMES])
        total = int(group_counts.sum())
        shares = group_counts / total if total else np.zeros(len(TIER_NAMES))
        bars = ax.bar(positions + (g - 0.5) * 0.4, shares, width=0.4,
                      color=GROUP_COLOURS[group], label=f"{group} (n = {total})")
        ax.bar_label(bars, labels=[str(int(n)) for n in group_counts], fontsize=8)
    ax.set_xticks(positions, labels=list(TIER_NAMES))
    ax.set_ylim(0.0, 1.12)
    ax.set_xlabel("benchmark tier (easy: r_cond > 0.20; learnable: 0.10 <= r_cond <= 0.20)")
    ax.set_ylabel("share of the group's observations")
    ax.set_title("Benchmark tiers (counts on the bars)")
    ax.legend(fontsize=8)
    return write_png(figure, path, dpi)


# --- 6. boundary variance -------------------------------------------------------------------


def _bar_value(value: float) -> str:
    return "–" if not math.isfinite(value) else f"{value:.1e}"


def boundary_variance(path: str | Path, summaries: Sequence[Mapping[str, Any]], *,
                      dpi: int = DEFAULT_DPI) -> Path:
    """Mean per-cell variance on the interior and the boundary parts of U, per method with
    K > 1 (K = 1 methods have no variance and are skipped).

    Args:
        path: the PNG to write.
        summaries: method summaries (:func:`flatlands.evaluation.tables.summarize`) with
            ``"method"``, ``"samples"`` and ``"boundary"``.
    """
    title = "Boundary vs interior variance"
    stochastic = [s for s in summaries if int(s["samples"]) > 1]
    if not stochastic:
        return _message_figure(path, title, "no stochastic method (K > 1)", dpi)
    labels = [str(s["method"]) for s in stochastic]
    colours = method_colours(labels)
    figure = _figure(max(4.0, 1.3 * len(labels) + 1.5), 4.2, dpi)
    ax = figure.subplots()
    positions = np.arange(len(labels), dtype=np.float64)
    parts = (("var_interior", -0.2, 0.45, ""), ("var_boundary", 0.2, 1.0, "//"))
    for key, shift, alpha, hatch in parts:
        stats = [_stat(s["boundary"].get(key)) for s in stochastic]
        means = np.array([m for m, _ in stats])
        spreads = np.array([sd for _, sd in stats])
        bars = ax.bar(positions + shift, np.nan_to_num(means), width=0.4,
                      yerr=np.nan_to_num(spreads), capsize=3, alpha=alpha, hatch=hatch,
                      color=[colours[label] for label in labels], edgecolor="black")
        ax.bar_label(bars, labels=[_bar_value(m) for m in means], fontsize=7, padding=2)
    ax.set_xticks(positions, labels=[_wrap(label, 18) for label in labels], fontsize=7)
    for tick, label in zip(ax.get_xticklabels(), labels, strict=True):
        tick.set_color(colours[label])
    ax.set_xlabel("method (K > 1)")
    ax.set_ylabel("mean per-cell Var p(1-p) (± std over observations)")
    ax.set_title(title)
    ax.legend(handles=[Patch(facecolor="0.6", alpha=0.45, edgecolor="black",
                             label="interior (>= 7 cells from GT non-floor)"),
                       Patch(facecolor="0.6", hatch="//", edgecolor="black",
                             label="boundary (within 7 cells of a floor edge)")],
              fontsize=7, loc="upper left")
    ax.set_ylim(top=ax.get_ylim()[1] * 1.25)  # room for the legend above the bars
    return write_png(figure, path, dpi)


# --- 6b. P(floor): reliability diagram and free-space curve ---------------------------------


def probability_calibration(path: str | Path, summaries: Sequence[Mapping[str, Any]], *,
                            dpi: int = DEFAULT_DPI) -> Path:
    """Two panels from each summary's ``"probability"`` block
    (:func:`flatlands.evaluation.calibration.summary`): the reliability diagram (mean P(floor)
    per bin against the share of its cells truly floor; the diagonal is calibrated) and the
    free-space curve (precision against recall of marking ``P >= t`` free, one point per
    bin edge, the target precision dotted). Methods without the block are left out.
    """
    title = "P(floor) on M_eval: reliability and free-space curve"
    present = [s for s in summaries if s.get("probability")]
    if not present:
        return _message_figure(path, title, "no probability histograms (evaluations older "
                               "than the free-space curve)", dpi)
    labels = [str(s["method"]) for s in present]
    colours = method_colours(labels)
    figure = _figure(11.0, 4.6, dpi)
    left, right = figure.subplots(1, 2)
    left.plot([0, 1], [0, 1], color="0.6", linestyle="--", linewidth=1)
    for summary, label in zip(present, labels, strict=True):
        block = summary["probability"]
        numbers = block["reliability"]
        mean_p = np.array(numbers["mean_p"], dtype=np.float64)
        share = np.array(numbers["floor_share"], dtype=np.float64)
        used = np.isfinite(mean_p) & np.isfinite(share)
        ece = float(numbers["ece"])
        left.plot(mean_p[used], share[used], marker="o", markersize=3, color=colours[label],
                  label=f"{label} (ECE {ece:.3f})")
        curve = block["free_curve"]
        precision = np.array([p["precision"] for p in curve], dtype=np.float64)
        recall = np.array([p["recall"] for p in curve], dtype=np.float64)
        shown = np.isfinite(precision) & np.isfinite(recall)
        right.plot(recall[shown], precision[shown], marker="o", markersize=3,
                   color=colours[label], label=label)
    target = float(present[0]["probability"]["recall_at_precision"]["precision"])
    right.axhline(target, color="0.5", linestyle=":", linewidth=1)
    left.set_xlim(0, 1)
    left.set_ylim(0, 1)
    left.set_xlabel("mean P(floor) in the bin")
    left.set_ylabel("share of the bin's cells truly floor")
    left.set_title("reliability diagram")
    left.legend(fontsize=7)
    right.set_xlabel("free recall (truly floor cells marked free)")
    right.set_ylabel("free precision (marked cells truly floor)")
    right.set_title(f"free-space curve, P >= t (dotted: precision {target})")
    right.legend(fontsize=7)
    figure.suptitle(title)
    return write_png(figure, path, dpi)


# --- 7. K-sensitivity -----------------------------------------------------------------------


def _curve(summary: Mapping[str, Any], group: str) -> tuple[np.ndarray, np.ndarray]:
    stats = [_stat(entry) for entry in summary.get("k_sensitivity", {}).get(group) or []]
    return (np.array([m for m, _ in stats], dtype=np.float64),
            np.array([s for _, s in stats], dtype=np.float64))


def k_sensitivity(path: str | Path, summaries: Sequence[Mapping[str, Any]], *,
                  dpi: int = DEFAULT_DPI) -> Path:
    """Best-of-k IoU against k = 1..K per method (± std band), ID and, when any value is
    finite, OOD in a second panel; K = 1 methods are a single marker at k = 1.

    Args:
        path: the PNG to write.
        summaries: method summaries with ``"method"``, ``"samples"`` and
            ``"k_sensitivity"`` ``{"ID": [[mean, std], ...], "OOD": ...}``.
    """
    title = "K-sensitivity: best-of-k IoU"
    if not summaries:
        return _message_figure(path, title, "no methods", dpi)
    groups = ["ID"] + (["OOD"] if any(np.isfinite(_curve(s, "OOD")[0]).any()
                                      for s in summaries) else [])
    labels = [str(s["method"]) for s in summaries]
    colours = method_colours(labels)
    figure = _figure(5.0 * len(groups) + 1.0, 4.0, dpi)
    axes = figure.subplots(1, len(groups), squeeze=False)[0]
    for ax, group in zip(axes, groups, strict=True):
        for summary, label in zip(summaries, labels, strict=True):
            means, spreads = _curve(summary, group)
            if len(means) == 0:
                continue
            if int(summary["samples"]) == 1 or len(means) == 1:
                ax.plot([1], means[:1], marker="s", linestyle="none", color=colours[label],
                        label=label)
                continue
            ks = np.arange(1, len(means) + 1)
            ax.plot(ks, means, marker="o", markersize=3, color=colours[label], label=label)
            ax.fill_between(ks, means - spreads, means + spreads, color=colours[label],
                            alpha=0.12, linewidth=0)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("k (best of the first k samples)")
        ax.set_ylabel("best-of-k IoU on M_eval")
        ax.set_title(f"{group}")
        ax.legend(fontsize=7)
    figure.suptitle(title)
    return write_png(figure, path, dpi)


# --- 8. sampler sweep -----------------------------------------------------------------------


def guidance_curve(path: str | Path, rows: Sequence[Mapping[str, Any]],
                   parameter: str = "guidance", *, label: str | None = None,
                   dpi: int = DEFAULT_DPI) -> Path:
    """IoU_b, MES and Var against the swept value (guidance scale or sampler steps), ID
    (and OOD, dashed, where present and finite), mean ± std over observations.

    Args:
        path: the PNG to write.
        rows: sweep rows (``sweep.json``) with ``"value"`` and
            ``"stochastic": {"ID": {"iou_best": [m, s], "mes": [m, s], "var": [m, s]}}``.
        parameter: ``"guidance"`` or ``"steps"`` (the x label).
        label: the swept method (in the title), optional.
    """
    if parameter not in SWEEP_AXIS_LABELS:
        raise ValueError(f"parameter must be one of {tuple(SWEEP_AXIS_LABELS)}, "
                         f"got {parameter!r}")
    title = f"{label + ': ' if label else ''}{parameter} sweep"
    if not rows:
        return _message_figure(path, title, "no sweep values", dpi)
    rows = sorted(rows, key=lambda row: _number(row["value"]))
    values = np.array([_number(row["value"]) for row in rows])
    panels = (("iou_best", "IoU_b (best-of-K IoU) ↑"), ("mes", "MES ↓"),
              ("var", "Var (mean p(1-p) on M_eval)"))
    figure = _figure(12.0, 3.6, dpi)
    axes = figure.subplots(1, len(panels))
    for ax, (key, name) in zip(axes, panels, strict=True):
        for group, style in (("ID", "-"), ("OOD", "--")):
            stats = [_stat(row.get("stochastic", {}).get(group, {}).get(key)) for row in rows]
            means = np.array([m for m, _ in stats])
            if group == "OOD" and not np.isfinite(means).any():
                continue
            ax.errorbar(values, means, yerr=np.array([s for _, s in stats]), marker="o",
                        linestyle=style, capsize=3, color=GROUP_COLOURS[group], label=group)
        ax.set_xlabel(SWEEP_AXIS_LABELS[parameter])
        ax.set_ylabel(name)
        ax.set_title(name.split(" (")[0].rstrip(" ↑↓"))
        ax.legend(fontsize=7)
    figure.suptitle(title)
    return write_png(figure, path, dpi)


# --- 8b. fusion along trajectories ----------------------------------------------------------


def trajectory_curves(path: str | Path, methods: Sequence[Mapping[str, Any]], *,
                      dpi: int = DEFAULT_DPI) -> Path:
    """Map IoU against frames fused, mean over scenes: each method's completed map (solid)
    and the observed map alone (dashed, the same for every method: drawn once).

    Args:
        path: the PNG to write.
        methods: ``trajectory_study.json``'s ``methods`` entries (``method``, ``scenes``
            with per-frame ``iou`` and ``iou_completed`` lists).
    """
    title = "Fused map IoU along the trajectories"
    if not methods or not methods[0]["scenes"]:
        return _message_figure(path, title, "no scene", dpi)
    colours = method_colours([entry["method"] for entry in methods])
    figure = _figure(6.4, 4.0, dpi)
    ax = figure.subplots()

    def mean_curve(rows: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
        length = min(len(row[key]) for row in rows)
        values = np.array([[_number(v) for v in row[key][:length]] for row in rows])
        return np.nanmean(values, axis=0)

    observed = mean_curve(methods[0]["scenes"], "iou")
    frames = np.arange(1, len(observed) + 1)
    ax.plot(frames, observed, linestyle="--", color="black", label="observed only")
    for entry in methods:
        curve = mean_curve(entry["scenes"], "iou_completed")
        ax.plot(np.arange(1, len(curve) + 1), curve, marker="o", markersize=3,
                color=colours[entry["method"]], label=f"{entry['method']} completed")
    ax.set_xlabel("frames fused")
    ax.set_ylabel("IoU with the true floor (near the path)")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=7)
    ax.set_title(title)
    return write_png(figure, path, dpi)


# --- 9. multi-solution panel ----------------------------------------------------------------


def multi_solution_panel(path: str | Path, observed_floor: np.ndarray, unobserved: np.ndarray,
                         valid: np.ndarray, solutions: np.ndarray,
                         samples_by_method: Mapping[str, np.ndarray], *,
                         dpi: int = DEFAULT_DPI) -> Path:
    """The inverse-problem figure: the shared F_obs, the J ground-truth solutions and their
    per-cell variance in the first row; then per method its K samples and their variance.

    Args:
        path: the PNG to write.
        observed_floor, unobserved, valid: bool ``(H, W)`` F_obs, U and V (shared).
        solutions: bool ``(J, H, W)`` the solutions consistent with the evidence.
        samples_by_method: method label -> bool ``(K, H, W)`` samples.
    """
    shape = _check_maps("multi-solution panel", observed_floor, unobserved, valid)
    solutions = _stack("solutions", solutions, shape)
    samples = {label: _stack(label, s, shape) for label, s in samples_by_method.items()}
    colours = method_colours(list(samples))
    maps = max([len(solutions), *(len(s) for s in samples.values())])
    width = maps + 2  # F_obs / method name, the maps, the variance
    figure = _figure(PANEL_INCHES * width + 0.6, PANEL_INCHES * (1 + len(samples)) + 0.6, dpi)
    axes = figure.subplots(1 + len(samples), width, squeeze=False)
    _map_panel(axes[0, 0], map_image(observed_floor, valid))
    _title(axes[0, 0], "F_obs (shared)")
    axes[0, 0].set_ylabel("ground truth", fontsize=7)
    lines = [("solution", solutions, "black")] + [
        ("sample", s, colours[label]) for label, s in samples.items()]
    for r, (kind, stack, colour) in enumerate(lines):
        if r > 0:
            _blank_panel(axes[r, 0], _wrap(list(samples)[r - 1], 16), colour)
        for j in range(maps):
            ax = axes[r, j + 1]
            if j < len(stack):
                _map_panel(ax, map_image(stack[j], valid))
                _title(ax, f"{kind} {j + 1}")
            else:
                _blank_panel(ax)
        _variance_panel(figure, axes[r, -1], variance_map(stack, unobserved, valid))
        _title(axes[r, -1], f"Var of the {kind}s on U & V")
    figure.suptitle(f"Multiple solutions: J = {len(solutions)} ground truths vs samples",
                    fontsize=9)
    return write_png(figure, path, dpi)
