"""Journal-column figure style; figures are built without pyplot (headless by construction)."""

from __future__ import annotations

import contextlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import matplotlib as mpl
import numpy as np
from matplotlib.figure import Figure

import tetherlift as tl

COLUMN_IN = 3.5
TWO_COLUMN_IN = 7.0

STYLE = {
    "font.size": 8,
    "axes.labelsize": 8,
    "axes.titlesize": 8,
    "legend.fontsize": 6.5,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "lines.linewidth": 1.0,
    "lines.markersize": 3.0,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.5,
    "legend.frameon": False,
    "svg.hashsalt": "tetherlift-report",
    "svg.fonttype": "none",
}


@dataclass(frozen=True)
class Look:
    """One way of drawing a line or a mark, and the words a caption or a legend uses for it.

    A figure draws with ``ax.plot(x, y, **LOOKS[name].kw(color=...))`` and its caption says
    ``LOOKS[name].words``: the caption's words for a style then come from the definition the
    plot is drawn with (``tests/pipeline/report/test_report_looks.py`` checks both against the drawn
    artists)."""

    words: str  #: what a caption calls it ("dashed", "ringed in red")
    kwargs: Mapping[str, Any] = field(default_factory=dict)  #: ``Line2D`` properties

    def kw(self, **extra: Any) -> dict[str, Any]:
        """The look's ``Line2D`` properties, with ``extra`` (a colour, a label) added."""
        return {**self.kwargs, **extra}


#: Every named look of the report's figures: the one table both the plotting and the caption
#: text read.
LOOKS: dict[str, Look] = {
    "solid": Look("solid", {"linestyle": "-"}),
    "dashed": Look("dashed", {"linestyle": "--"}),
    "dotted": Look("dotted", {"linestyle": ":"}),
    "dots": Look("dots", {"linestyle": "none", "marker": "o"}),
    # Drawn over a run's own (filled) dot, whose colour stays visible inside the ring.
    "slack": Look(
        "ringed in red",
        {
            "linestyle": "none",
            "marker": "o",
            "markersize": 4.5,
            "markerfacecolor": "none",
            "markeredgecolor": "tab:red",
            "markeredgewidth": 0.7,
        },
    ),
    "no_release": Look("×", {"linestyle": "none", "marker": "x"}),
    # The caps matplotlib draws at the ends of horizontal error bars (``barh(xerr=...)``).
    "interval": Look("whiskers", {"linestyle": "none", "marker": "|"}),
}


def words(name: str) -> str:
    """What a caption calls the look ``name`` of :data:`LOOKS`."""
    return LOOKS[name].words


#: Most points a plotted curve keeps; a longer one is thinned to its envelope (:func:`thin`).
MAX_CURVE_POINTS = 4000


def thin(x, y, max_points: int = MAX_CURVE_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """``(x, y)`` of a curve sorted by ``x``, or, when it has more than ``max_points`` points,
    its envelope: the lowest and the highest point of each of ``max_points / 2`` runs of
    consecutive samples, in order. At a figure's resolution (a few hundred pixels across)
    the drawn line is the same, peaks and valleys included; a million-run sweep then plots in
    milliseconds and its SVG stays small. Curves up to ``max_points`` are returned whole."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n = x.size
    if n <= max_points:
        return x, y
    bins = max_points // 2
    per_bin = -(-n // bins)
    padded = np.concatenate([y, np.full(bins * per_bin - n, y[-1])]).reshape(bins, per_bin)
    start = np.arange(bins) * per_bin
    lowest, highest = start + padded.argmin(axis=1), start + padded.argmax(axis=1)
    keep = np.concatenate([lowest, highest, [0, n - 1]])
    keep = np.unique(np.minimum(keep, n - 1))
    return x[keep], y[keep]


#: A curve of at most this many points is drawn with a marker at each (:func:`curve`); the
#: markers of a longer one would merge into a band, and it is drawn as a line.
MAX_MARKED_POINTS = 200
#: Scattered marks (:func:`spread_marks`) keep one point per cell of a grid this many cells
#: across each axis: a mark (4-5 pt) is about a fiftieth of a column figure's panel, so marks
#: closer than that overlap, and thousands of them would hide the curves as one band.
MARK_CELLS = 60


def curve(ax, x, y, fmt: str = "o-", breaks=None, **kwargs) -> None:
    """Plot the curve ``(x, y)`` (sorted by ``x``) with ``fmt``: whole, markers and all, up to
    :data:`MAX_MARKED_POINTS` points; a longer one through its :func:`thin` envelope, as a
    line without ``fmt``'s marker when ``fmt`` has a line, so that a million-run sweep draws
    in milliseconds. ``breaks`` (booleans, one per pair of neighbours, e.g.
    :func:`release_moves`) leaves out the line between the neighbours it marks (their
    markers stay): a line across a jump would show values no run has. A thinned curve is
    drawn whole."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.size > MAX_MARKED_POINTS:
        x, y = thin(x, y)
        fmt = "-" if "-" in fmt else fmt
        kwargs.pop("ms", None)
    elif breaks is not None and x.size > 1:
        cut = np.flatnonzero(np.asarray(breaks, dtype=bool)) + 1
        x, y = np.insert(x, cut, np.nan), np.insert(y, cut, np.nan)
    ax.plot(x, y, fmt, **kwargs)


def release_moves(wait_s, period_s) -> np.ndarray:
    """Where a sampled curve's release moves to another vertical crossing: ``out[i]`` is True
    when the waits from the end of deployment to the release (s) of samples ``i`` and
    ``i + 1`` differ by more than a quarter of ``period_s`` (the initial orbit's period, s;
    one value or one per sample). Within one crossing the wait moves smoothly with the swept
    value; from one crossing to the next it jumps by about half a libration period
    (``period / (2 sqrt 3)``, Eq. 20), and the metrics with it."""
    t = np.asarray(wait_s, dtype=float)
    if t.size < 2:
        return np.zeros(0, dtype=bool)
    period = np.broadcast_to(np.asarray(period_s, dtype=float), t.shape)
    return np.nan_to_num(np.abs(np.diff(t)), nan=0.0) > 0.25 * period[1:]


def jumps(y, fraction: float, log: bool = False) -> np.ndarray:
    """Where a sampled curve jumps: ``out[i]`` is True when ``y[i + 1]`` and ``y[i]`` differ
    by more than ``fraction`` of the curve's range (of ``log10 y`` with ``log``, for a
    panel on a log scale)."""
    y = np.asarray(y, dtype=float)
    if log:
        y = np.log10(np.where(y > 0, y, np.nan))
    finite = y[np.isfinite(y)]
    if y.size < 2 or finite.size < 2:
        return np.zeros(max(y.size - 1, 0), dtype=bool)
    span = float(finite.max() - finite.min())
    return np.nan_to_num(np.abs(np.diff(y)), nan=0.0) > fraction * span


def spread_marks(x, y=None, cells: int = MARK_CELLS) -> np.ndarray:
    """Indices of the points of ``(x, y)`` to draw as marks: all of at most ``cells`` points;
    of more, the first point in each cell of a ``cells`` x ``cells`` grid over their range
    (of ``x`` alone when ``y`` is None), so that every place that has marks keeps one."""
    x = np.asarray(x, dtype=float)
    if x.size <= cells:
        return np.arange(x.size)
    columns = [x] if y is None else [x, np.asarray(y, dtype=float)]
    keys = []
    for v in columns:
        finite = v[np.isfinite(v)]
        lo, hi = (finite.min(), finite.max()) if finite.size else (0.0, 0.0)
        scale = (cells - 1) / (hi - lo) if hi > lo else 0.0
        keys.append(np.nan_to_num((v - lo) * scale, nan=-1.0).round().astype(np.int64))
    key = keys[0] if y is None else keys[0] * (cells + 1) + keys[1]
    return np.sort(np.unique(key, return_index=True)[1])


def marks(ax, x, y, fmt: str | None = None, **kwargs) -> None:
    """Plot the points ``(x, y)`` as separate marks ``fmt`` (or the marker of ``kwargs``, a
    :class:`Look`'s): their :func:`spread_marks`."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    kept = spread_marks(x, y)
    ax.plot(x[kept], y[kept], *([] if fmt is None else [fmt]), **kwargs)


@contextlib.contextmanager
def journal_style():
    with mpl.rc_context(STYLE):
        yield


def new_figure(width_in: float = COLUMN_IN, height_in: float = 2.6, ncols: int = 1, nrows: int = 1):
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


#: Colours told apart at a glance, also by colour-blind readers (Okabe and Ito's palette less
#: its vermillion and yellow: the slack ring is red, and yellow vanishes on white).
DISTINCT = ("#000000", "#0072B2", "#56B4E9", "#009E73", "#E69F00", "#CC79A7")


def distinct_colors(count: int) -> list:
    """``count`` colours of :data:`DISTINCT` in order (viridis beyond its six): for a few
    curves whose neighbours a reader must tell apart."""
    return list(DISTINCT[:count]) if count <= len(DISTINCT) else colors(count)


def colors(count: int) -> list:
    cmap = mpl.colormaps["viridis"]
    if count <= 1:
        return [cmap(0.2)]
    return [cmap(0.9 * i / (count - 1)) for i in range(count)]


def note(ax, text: str, loc: str = "upper left") -> None:
    """A small boxed text in a corner of ``ax``."""
    x, ha = (0.03, "left") if "left" in loc else (0.97, "right")
    y, va = (0.95, "top") if "upper" in loc else (0.05, "bottom")
    ax.text(
        x,
        y,
        text,
        transform=ax.transAxes,
        ha=ha,
        va=va,
        fontsize=6.5,
        bbox={"boxstyle": "round,pad=0.3", "fc": "white", "ec": "0.6", "lw": 0.5},
    )


def no_release_strip(fig, ax):
    """Split ``ax``'s cell into the panel and a thin strip below it, sharing x, where
    :func:`mark_no_release` marks the runs that did not release: they have no gain, and a
    mark inside the panel would read as a value on its y axis. Returns ``(panel, strip)``;
    give the x label to the strip."""
    spec = ax.get_subplotspec()
    ax.remove()
    inner = spec.subgridspec(2, 1, height_ratios=[13, 1], hspace=0.0)
    panel = fig.add_subplot(inner[0])
    strip = fig.add_subplot(inner[1], sharex=panel)
    panel.tick_params(labelbottom=False)
    strip.set_ylim(0, 1)
    strip.set_yticks([])
    strip.grid(False)
    strip.set_ylabel("no\nrelease", rotation=0, ha="right", va="center", fontsize=6)
    return panel, strip


def strip_row(i: int, curves) -> float:
    """The height (strip fraction) of curve ``i``'s marks in a :func:`no_release_strip`."""
    return 0.5 if len(curves) < 2 else 0.25 + 0.5 * i / (len(curves) - 1)


def mark_no_release(ax, group, x_column: str, color, y: float = 0.03, ms: float = 4, label=None):
    """Mark the runs of ``group`` that were not released as crosses at height ``y`` (axes
    fraction) above their x: a gap in a curve then shows why it is there. Draw them in a
    :func:`no_release_strip`, not in a panel with a y scale."""
    failed = group[group["status"] != tl.RELEASED]
    if failed.empty:
        return
    kwargs = {} if label is None else {"label": label}
    x = failed[x_column].to_numpy(float)
    look = LOOKS["no_release"].kw(color=color, transform=ax.get_xaxis_transform(), ms=ms)
    marks(ax, x, np.full(len(x), y), **look, **kwargs)


def mark_slack(ax, df, x_column: str, y_column: str) -> int:
    """Ring the released runs of ``df`` whose tether went slack (``taut == 0``: the tension
    was negative while deployed or librating, so the rigid-tether model does not hold there)
    at their ``(x, y)``, with the share of slack runs among all runs in the legend (also when
    there are none); returns their number. A table without ``taut`` marks nothing."""
    if "taut" not in df.columns or df.empty:
        return 0
    slack = df[df["taut"] == 0.0]
    known = int(df["taut"].notna().sum())
    share = f"{len(slack)}/{known} runs"
    shown = slack[slack["status"] == tl.RELEASED]
    if len(slack):
        marks(ax, shown[x_column], shown[y_column], **LOOKS["slack"].kw(label=f"slack, {share}"))
    else:
        ax.plot([], [], " ", label=f"slack: none, {share}")
    return len(slack)
