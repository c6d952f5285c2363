"""The report's figures: one style, the same color for the same method everywhere.

Figures are built with matplotlib's object API on the Agg canvas (no pyplot, no global state, no
display needed) and returned as PNG bytes.
"""

from __future__ import annotations

import io
import math
import textwrap
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
from matplotlib import colormaps, rc_context
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.ticker import FixedFormatter, FixedLocator, FuncFormatter, LogLocator, NullLocator

from . import tables

DPI = 100
STYLE = {
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
}
LABEL_CHARS = 40
MAX_LINES = 8  # methods per panel: more and a reader cannot tell the lines apart
PANEL_COLUMNS = 3
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
# Distinct colours first (tab10, Kelly's, Dark2, Set1 without its grey and yellow), then paler ones;
# a colour is never given to two methods of a report.
_PALETTES = (("tab10", None), ("kelly", None), ("Dark2", None), ("Set1", (0, 1, 2, 3, 4, 6, 7)),
             ("tab20", range(1, 20, 2)), ("tab20b", None), ("tab20c", None), ("Set2", None), ("Accent", None))
# Kelly's colours of maximum contrast (without white and black)
_KELLY = ("#F3C300", "#875692", "#F38400", "#A1CAF1", "#BE0032", "#C2B280", "#848482", "#008856", "#E68FAC",
          "#0067A5", "#F99379", "#604E97", "#F6A600", "#B3446C", "#DCD300", "#882D17", "#8DB600", "#654522",
          "#E25822", "#2B3D26")
COLOR_DISTANCE = 0.22  # least RGB distance between two methods' colours (30 colours, then hues)


def _palette() -> list[tuple[float, ...]]:
    colors: list[tuple[float, ...]] = []
    for name, picks in _PALETTES:
        cmap = [to_rgb(k) for k in _KELLY] if name == "kelly" else colormaps[name].colors
        for i in picks if picks is not None else range(len(cmap)):
            c = tuple(round(float(v), 4) for v in cmap[i][:3])
            too_pale = sum(c) / 3 > 0.85
            if not too_pale and all(math.dist(c, o) > COLOR_DISTANCE for o in colors):
                colors.append(c)
    return colors


PALETTE = _palette()


def color_map(labels: Sequence[str]) -> dict[str, tuple[float, ...]]:
    """A colour per method, never the same for two: by position in the sorted list of the run's
    methods (and the compared run's), from ``PALETTE``, then evenly spaced darker hues beyond it."""
    ordered = sorted(set(labels))
    extra = len(ordered) - len(PALETTE)
    hues = [tuple(0.6 * v for v in colormaps["hsv"](i / max(1, extra))[:3]) for i in range(max(0, extra))]
    colors = PALETTE + hues
    return {label: tuple(colors[i]) for i, label in enumerate(ordered)}


def method_styles(labels: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Colour, line style and marker per method, the same in every figure of a report."""
    colors = color_map(labels)
    return {label: {"color": colors[label], "linestyle": "-", "marker": MARKERS[i % len(MARKERS)]}
            for i, label in enumerate(sorted(colors))}


def family_panels(labels: Sequence[str], families: Mapping[str, str], max_lines: int = MAX_LINES
                  ) -> list[tuple[str, list[str]]]:
    """Small multiples: the methods grouped by family into panels of at most ``max_lines`` (small
    families share a panel, a large one is split), each titled by its families."""
    by_family: dict[str, list[str]] = {}
    for label in sorted(set(labels)):
        by_family.setdefault(str(families.get(label) or "other"), []).append(label)
    panels: list[tuple[list[str], list[str]]] = []
    for family in sorted(by_family):
        members = by_family[family]
        chunks = [members[i:i + max_lines] for i in range(0, len(members), max_lines)]
        for k, chunk in enumerate(chunks):
            name = family if len(chunks) == 1 else f"{family} ({k + 1}/{len(chunks)})"
            if panels and len(chunks) == 1 and len(panels[-1][1]) + len(chunk) <= max_lines:
                panels[-1][0].append(name)
                panels[-1][1].extend(chunk)
            else:
                panels.append(([name], list(chunk)))
    return [(", ".join(names), members) for names, members in panels]


def plot_text(label: str) -> str:
    """Plugin text as matplotlib shows it literally: no mathtext, bounded length."""
    text = str(label).replace("\n", " ")
    if len(text) > LABEL_CHARS:
        text = text[: LABEL_CHARS - 1] + "…"
    return text.replace("$", r"\$")


def _figure(width: float = 8.0, height: float = 4.0, ncols: int = 1) -> tuple[Figure, list]:
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(1, ncols, i + 1) for i in range(ncols)]
    return fig, axes


def _panel_grid(count: int, ncols: int = PANEL_COLUMNS, width: float = 4.2, height: float = 3.6,
                rows_of: int | None = None) -> tuple[Figure, list]:
    """``count`` panels, ``ncols`` to a row (``rows_of``: exactly that many columns per row)."""
    ncols = max(1, rows_of or min(ncols, count))
    nrows = max(1, -(-count // ncols))
    # at least 8 inches wide, so the figure's title fits above a single panel
    fig = Figure(figsize=(max(8.0, width * ncols), height * nrows), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(nrows, ncols, i + 1) for i in range(count)]
    return fig, axes


def _title(ax, text: str, size: float = 9, pad: float = 4) -> None:
    """A panel title wrapped to its panel's width, so neighbouring titles never overlap."""
    width_in = ax.get_position().width * ax.figure.get_size_inches()[0]
    ax.set_title(textwrap.fill(text, max(24, int(width_in * 72 / (0.6 * size)))), fontsize=size, pad=pad)


def _panel_legend(ax, ncols: int = 2) -> None:
    """The panel's own legend, below its axes: it covers no data and no neighbour's title."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        # a fixed distance below the axes (in font units, whatever the panel's height): clear of the tick
        # labels and the axis label
        ax.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), borderaxespad=5.8, ncols=ncols,
                  frameon=False, fontsize=7, handlelength=1.8, columnspacing=1.0)


def _lean_log(axis) -> None:
    """Log axis with at most ~6 labelled decades and no minor ticks: readable, and much faster to lay out
    when the data span many decades."""
    axis.set_major_locator(LogLocator(base=10, numticks=7))
    axis.set_minor_locator(NullLocator())


def render_png(draw: Callable[..., Figure], *args: Any) -> bytes:
    """Draw one figure in the report's style and return it as PNG bytes."""
    with rc_context(STYLE):
        fig = draw(*args)
        buffer = io.BytesIO()
        # no Software metadata: the same data gives the same bytes, so committed figures diff cleanly
        fig.savefig(buffer, format="png", dpi=DPI, metadata={"Software": None})
    return buffer.getvalue()


def _value_ticks(ax, values: Sequence[float]) -> None:
    """Log-2 x axis ticked at the grid's own values (4, 8, 16 or 3, 4, 5, 6), not at powers of 2."""
    grid = sorted({float(v) for v in values if np.isfinite(v) and v > 0})
    ax.set_xscale("log", base=2)
    if grid and len(grid) <= 12:
        ax.xaxis.set_major_locator(FixedLocator(grid))
        ax.xaxis.set_major_formatter(FixedFormatter([f"{v:g}" for v in grid]))
        ax.xaxis.set_minor_locator(NullLocator())


def _empty(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes)
    ax.set_xticks([])
    ax.set_yticks([])


def _no_marker(style: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in style.items() if k != "marker"}


def success_vs_faces(success: pd.DataFrame, styles: dict, families: Mapping[str, str]) -> Figure:
    panels = family_panels(list(success.index), families)
    fig, axes = _panel_grid(len(panels), height=3.4)
    for ax, (title, members) in zip(axes, panels, strict=True):
        for label in members:
            row = success.loc[label]
            ax.plot(row.index.astype(float), row.to_numpy() * 100, ms=3, **styles[label], label=plot_text(label))
        _value_ticks(ax, success.columns.astype(float))
        ax.set_xlabel("pyramid face count m")
        ax.set_ylabel("feasible solves optimal (%)")
        ax.set_ylim(-3, 103)
        _title(ax, title)
        _panel_legend(ax)
    fig.suptitle("Success rate against m, pyramid methods (exact-cone methods: summary table)")
    return fig


def _error_bands(ax: Any, errors: pd.DataFrame, color: Any, label: str, floor: float) -> None:
    """|relative error| against m: the median line with IQR and min-max bands (at least ``floor``, for
    the log scale). The point pyramid's and the soft cone's accuracy figures both draw it."""
    g = errors.assign(abs_error=np.maximum(errors["relative_error"].abs(), floor)).groupby("faces")["abs_error"]
    stats = g.agg(median="median", low="min", high="max", q25=lambda s: s.quantile(0.25),
                  q75=lambda s: s.quantile(0.75))
    m = stats.index.to_numpy(float)
    ax.fill_between(m, stats["low"], stats["high"], color=color, alpha=0.12, lw=0)
    ax.fill_between(m, stats["q25"], stats["q75"], color=color, alpha=0.3, lw=0)
    ax.plot(m, stats["median"], "o-", ms=3, color=color, label=label)


def accuracy_vs_faces(errors: pd.DataFrame, violation: pd.DataFrame, tolerance: float,
                      brackets: pd.DataFrame | None = None) -> Figure:
    fig, (ax, bx) = _figure(10, 4.8, ncols=2)
    colors = {"outer": "tab:blue", "inner": "tab:orange"}
    floor = 1e-16
    if errors.empty:
        _empty(ax, "no pyramid rows with reference optima")
    else:
        grid = np.geomspace(max(3.0, errors["faces"].min()), errors["faces"].max() * 1.05, 200)
        for pyramid in ("outer", "inner"):
            e = errors[errors["pyramid"] == pyramid]
            if e.empty:
                continue
            _error_bands(ax, e, colors[pyramid], f"{pyramid}: median (bands: IQR, min-max)", floor)
            curve = "1/cos(π/m) - 1" if pyramid == "outer" else "1 - cos(π/m)"
            ax.plot(grid, tables.friction_coefficient_error(grid, pyramid), ":", color=colors[pyramid],
                    label=f"{pyramid}: single-contact mu error {curve}")
            b = brackets[brackets["pyramid"] == pyramid] if brackets is not None and len(brackets) else None
            if b is not None and len(b) and np.isfinite(b["worst_width"]).any():
                ax.plot(b["faces"].to_numpy(float), np.maximum(b["worst_width"].to_numpy(float), floor), "--",
                        color=colors[pyramid], lw=1.0, label=f"{pyramid}: worst bracket width (a bound)")
        ax.axhline(tolerance, color="0.3", lw=0.8, ls="-.", label=f"solver tolerance {tolerance:g}")
        _value_ticks(ax, errors["faces"])
        ax.set_yscale("log")
        _lean_log(ax.yaxis)
    ax.set_xlabel("pyramid face count m")
    ax.set_ylabel("|relative error of ||f||| vs exact cone (1)")
    ax.set_title("Linearization error of the pyramid optimum")
    if violation.empty:
        _empty(bx, "no optimal outer-pyramid answers")
    else:
        m = violation["faces"].to_numpy(float)
        bx.plot(m, np.maximum(violation["median"], floor), "s-", ms=3, color="tab:green",
                label="right: cone violation, median (IQR)")
        bx.fill_between(m, np.maximum(violation["q25"], floor), np.maximum(violation["q75"], floor),
                        color="tab:green", alpha=0.3, lw=0)
        bx.plot(m, np.maximum(violation["worst"], floor), "v--", ms=3, color="tab:red",
                label="right: cone violation, worst")
        _value_ticks(bx, m)
        bx.set_yscale("log")
        _lean_log(bx.yaxis)
    bx.set_xlabel("pyramid face count m")
    bx.set_ylabel("cone violation / max(1, ||w||) (1)")
    bx.set_title("Outer pyramid answers: violation of the true cone")
    handles, labels = [], []
    for axis in (ax, bx):
        h, lab = axis.get_legend_handles_labels()
        handles += h
        labels += lab
    if handles:  # below the plots, so it hides no data
        fig.legend(handles, labels, loc="outside lower center", ncols=2, frameon=False)
    return fig


def _median_band(ax, q: pd.DataFrame, by: str, styles: dict, members: Sequence[str]) -> None:
    for label in members:
        g = q[q["label"] == label].sort_values(by)
        if g.empty:
            continue
        x = g[by].to_numpy(float)
        ax.fill_between(x, g["q25"], g["q75"], color=styles[label]["color"], alpha=0.15, lw=0)
        ax.plot(x, g["median"], ms=3, **styles[label], label=plot_text(label))


def time_vs_faces(by_faces: pd.DataFrame, exact: pd.DataFrame, styles: dict, families: Mapping[str, str]) -> Figure:
    """Pyramid methods over m; exact-cone methods, which have no m, as a horizontal reference line
    (their median over every n) in their family's panel."""
    labels = sorted(set(by_faces["label"]) | set(exact["label"]))
    panels = family_panels(labels, families)
    fig, axes = _panel_grid(len(panels))
    grid = by_faces["faces"] if len(by_faces) else pd.Series([4.0, 32.0])
    for ax, (title, members) in zip(axes, panels, strict=True):
        scaled = by_faces.assign(median=by_faces["median"] * 1e6, q25=by_faces["q25"] * 1e6,
                                 q75=by_faces["q75"] * 1e6)
        _median_band(ax, scaled, "faces", styles, members)
        drawn = list(scaled.loc[scaled["label"].isin(members), ["q25", "q75"]].to_numpy(float).ravel())
        for label in members:
            e = exact[exact["label"] == label]
            if len(e):
                level = float(e["median"].iloc[0]) * 1e6
                drawn.append(level)
                share = float(e["count"].iloc[0]) / max(int(e["feasible"].iloc[0]), 1)
                # a median of a few optimal answers must not pass for a fast method
                note = f"exact, {share:.0%} optimal" if share < 0.5 else "exact cone, no m"
                ax.axhline(level, color=styles[label]["color"], ls="--", lw=1.2, label=plot_text(f"{label} ({note})"))
        _value_ticks(ax, grid)
        ax.set_xlim(float(grid.min()) / 1.1, float(grid.max()) * 1.1)
        ax.set_yscale("log")
        values = [v for v in drawn if np.isfinite(v) and v > 0]
        _lean_log(ax.yaxis)
        if values:  # a panel of reference lines alone gets its own range and ticks
            low, high = min(values) / 1.6, max(values) * 1.6
            ax.set_ylim(low, high)
            if high / low < 20:  # less than about a decade: label 1-2-5 steps, not only powers of ten
                ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
                ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
        ax.set_xlabel("pyramid face count m")
        ax.set_ylabel("solve time (us)")
        _title(ax, title)
        _panel_legend(ax)
    fig.suptitle("Solve time against m: median over all n of optimal answers on feasible problems (band: IQR)")
    return fig


def time_vs_contacts(by_n: pd.DataFrame, styles: dict, families: Mapping[str, str]) -> Figure:
    panels = family_panels(list(by_n["label"].unique()), families)
    fig, axes = _panel_grid(len(panels))
    for ax, (title, members) in zip(axes, panels, strict=True):
        scaled = by_n.assign(median=by_n["median"] * 1e6, q25=by_n["q25"] * 1e6, q75=by_n["q75"] * 1e6)
        _median_band(ax, scaled, "n", styles, members)
        _value_ticks(ax, by_n["n"])
        ax.set_yscale("log")
        _lean_log(ax.yaxis)
        ax.set_xlabel("contacts n")
        ax.set_ylabel("solve time (us)")
        _title(ax, title)
        _panel_legend(ax)
    fig.suptitle("Solve time against n: median over all m of optimal answers on feasible problems (band: IQR)")
    return fig


def iterations_vs_faces(q: pd.DataFrame, styles: dict, families: Mapping[str, str]) -> Figure:
    if q.empty:
        fig, (ax,) = _figure(8, 3.6)
        _empty(ax, "no iterative method in this run")
        return fig
    panels = family_panels(list(q["label"].unique()), families)
    fig, axes = _panel_grid(len(panels))
    for ax, (title, members) in zip(axes, panels, strict=True):
        _median_band(ax, q, "faces", styles, members)
        _value_ticks(ax, q["faces"])
        ax.set_yscale("log")
        _lean_log(ax.yaxis)
        ax.set_xlabel("pyramid face count m")
        ax.set_ylabel("iterations (count)")
        _title(ax, title)
        _panel_legend(ax)
    fig.suptitle("Iterations against m, pyramid methods that report them (median, band: IQR)")
    return fig


def _class_panels(by_class: Mapping[tuple[str, str], pd.DataFrame], families: Mapping[str, str]
                  ) -> list[tuple[str, pd.DataFrame, list[str]]]:
    panels = []
    for problem_class, frame in by_class.items():
        if frame.empty:
            continue
        for title, members in family_panels(list(frame.columns), families):
            panels.append((f"{tables.class_name(problem_class)}: {title}", frame, members))
    return panels


def performance_profile(by_class: Mapping[tuple[str, str], pd.DataFrame], styles: dict,
                        families: Mapping[str, str]) -> Figure:
    """One panel per (problem class, family group): ratios are taken within the class."""
    panels = _class_panels(by_class, families)
    if not panels:
        fig, (ax,) = _figure(8, 4)
        _empty(ax, "no instance solved by any method")
        return fig
    fig, axes = _panel_grid(len(panels), width=4.6)
    for ax, (title, ratios, members) in zip(axes, panels, strict=True):
        finite = ratios.to_numpy()[np.isfinite(ratios.to_numpy())]
        tau_max = max(2.0, float(finite.max()) * 1.2) if finite.size else 2.0
        for label in members:
            r = np.sort(ratios[label].to_numpy())
            r = r[np.isfinite(r)]
            share = np.arange(1, len(r) + 1) / len(ratios)
            x = np.concatenate([[1.0], r, [tau_max]])
            y = np.concatenate([[0.0], share, [share[-1] if len(share) else 0.0]])
            ax.step(x, y, where="post", **_no_marker(styles[label]), label=plot_text(label), lw=1.4)
        ax.set_xscale("log", base=2)
        ax.set_xlim(1.0, tau_max)
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("tau: time / best time in the class (ratio)")
        ax.set_ylabel("share of instances within tau (1)")
        _title(ax, f"{title} ({len(ratios)} instances)")
        _panel_legend(ax)
    fig.suptitle("Dolan-More performance profiles of solve time, within each problem class (failures never solved)")
    return fig


def data_profile(by_class: Mapping[tuple[str, str], pd.DataFrame], styles: dict, families: Mapping[str, str],
                 budgets_s: Sequence[float]) -> Figure:
    """More-Wild data profiles: per method, the share of the class's feasible problems solved to the
    preset within a time budget, against the budget; the fixed budgets marked."""
    panels = _class_panels(by_class, families)
    if not panels:
        fig, (ax,) = _figure(8, 4)
        _empty(ax, "no feasible problem with a timed answer")
        return fig
    fig, axes = _panel_grid(len(panels), width=4.6)
    for ax, (title, times, members) in zip(axes, panels, strict=True):
        finite = times.to_numpy()[np.isfinite(times.to_numpy())] * 1e6
        low = min(float(finite.min()) * 0.8, budgets_s[0] * 1e6 * 0.5) if finite.size else 1.0
        high = max(float(finite.max()) * 1.25, budgets_s[-1] * 1e6 * 2) if finite.size else 1e4
        for label in members:
            t = np.sort(times[label].to_numpy() * 1e6)
            t = t[np.isfinite(t)]
            share = np.arange(1, len(t) + 1) / len(times)
            x = np.concatenate([[low], t, [high]])
            y = np.concatenate([[0.0], share, [share[-1] if len(share) else 0.0]])
            ax.step(x, y, where="post", **_no_marker(styles[label]), label=plot_text(label), lw=1.4)
        for budget in budgets_s:
            ax.axvline(budget * 1e6, color="0.4", ls=":", lw=0.8)
            # above the plot area, where no line can cover it
            ax.annotate(budget_text(budget), (budget * 1e6, 1.0), xycoords=("data", "axes fraction"),
                        xytext=(0, 2), textcoords="offset points", ha="center", va="bottom", fontsize=7,
                        color="0.3")
        ax.set_xscale("log")
        _lean_log(ax.xaxis)
        ax.set_xlim(low, high)
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("time budget (us)")
        ax.set_ylabel("share of problems solved (1)")
        _title(ax, f"{title} ({len(times)} problems)", pad=12)
        _panel_legend(ax)
    fig.suptitle("Data profiles (More-Wild): share of feasible problems solved to the preset within a time budget")
    return fig


def budget_text(seconds: float) -> str:
    """A time budget as a person writes it: 10 us, 100 us, 1 ms."""
    return f"{seconds * 1e3:g} ms" if seconds >= 1e-3 else f"{seconds * 1e6:g} us"


def pareto(points: pd.DataFrame, styles: dict, families: Mapping[str, str]) -> Figure:
    """Columns: the (up to) three problem sizes n with the most points; rows: family groups. Each
    panel draws its methods' points and the whole front of that n (grey), so every panel shows
    where its family stands."""
    sizes = sorted(points["n"].dropna().unique()) if len(points) else []
    if not sizes:
        fig, (ax,) = _figure(8, 3.6)
        _empty(ax, "no optimal L2 answers with an exact-cone reference")
        return fig
    # The three sizes with the most points (the sweep's own grid, not a problem set's odd sizes).
    counts = points.groupby("n").size()
    shown = sorted(counts.sort_values(ascending=False, kind="stable").index[:3])
    panels = family_panels(list(points["label"].unique()), families)
    fig, axes = _panel_grid(len(panels) * len(shown), rows_of=len(shown), width=4.0, height=3.4)
    floor = 1e-12
    x_all = points["time_s"].to_numpy(float) * 1e6
    y_all = np.maximum(points["error"].to_numpy(float), floor)
    xlim = (x_all.min() / 1.5, x_all.max() * 1.5)
    ylim = (y_all.min() / 3, y_all.max() * 3)
    for row, (title, members) in enumerate(panels):
        for col, n in enumerate(shown):
            ax = axes[row * len(shown) + col]
            p = points[points["n"] == n]
            front = p[p["pareto"]].sort_values("time_s")
            ax.step(front["time_s"] * 1e6, np.maximum(front["error"], floor), where="post", color="0.55", lw=0.9,
                    label="front of all methods")
            for label in members:
                g = p[p["label"] == label]
                if g.empty:
                    continue
                ax.scatter(g["time_s"] * 1e6, np.maximum(g["error"], floor), s=16, color=styles[label]["color"],
                           marker=styles[label]["marker"], label=plot_text(label), alpha=0.9, lw=0)
                for t, e, m, on in zip(g["time_s"], g["error"], g["faces"], g["pareto"], strict=True):
                    if on:
                        ax.annotate("exact" if m == 0 else f"{m:g}", (t * 1e6, max(e, floor)), xytext=(3, 2),
                                    textcoords="offset points", fontsize=6)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlim(*xlim)
            ax.set_ylim(*ylim)
            _lean_log(ax.xaxis)
            _lean_log(ax.yaxis)
            _title(ax, f"n = {int(n)}: {title}")
            ax.set_xlabel("median solve time (us)")
            if col == 0:
                ax.set_ylabel("median |gap to exact| (1)")
            _panel_legend(ax)
    fig.suptitle("Accuracy against time (labels: m of front points; exact: exact cone)")
    return fig


def trajectory_latency(traj: pd.DataFrame, styles: dict, families: Mapping[str, str]) -> Figure:
    """One row of panels per trajectory length (latencies of 8- and 25-step trajectories apart),
    family groups across."""
    if traj.empty:
        fig, (ax,) = _figure(8, 3.6)
        _empty(ax, "no trajectory rows")
        return fig
    traj = traj.assign(latency_us=tables.step_latency_s(traj) * 1e6,
                       trajectory_steps=tables.trajectory_lengths(traj))
    lengths = sorted(traj["trajectory_steps"].unique())
    panels = family_panels(list(traj["label"].unique()), families)
    fig, axes = _panel_grid(len(lengths) * len(panels), rows_of=len(panels), width=4.6, height=3.4)
    top = float(np.nanmax(traj["latency_us"])) if traj["latency_us"].notna().any() else 1.0
    for row, length in enumerate(lengths):
        part = traj[traj["trajectory_steps"] == length]
        for col, (title, members) in enumerate(panels):
            ax = axes[row * len(panels) + col]
            for label in members:
                g = part[part["label"] == label]
                if g.empty:
                    continue
                solved = g[g["timed"]].groupby("trajectory_step")["latency_us"].median()  # optimal steps
                ax.plot(solved.index, solved.to_numpy(), lw=1, **_no_marker(styles[label]), label=plot_text(label))
                failed = g[~g["solved"]].groupby("trajectory_step")["latency_us"].median()
                if len(failed):
                    ax.plot(failed.index, failed.fillna(top).to_numpy(), "x", color=styles[label]["color"], ms=5)
            for deadline in tables.DEADLINES_S:
                ax.axhline(deadline * 1e6, color="0.3", ls="--", lw=0.8)
                # right of the plot area, where no line can cover it
                ax.annotate(budget_text(deadline), (1.0, deadline * 1e6), xycoords=("axes fraction", "data"),
                            xytext=(3, 0), textcoords="offset points", fontsize=7, va="center", annotation_clip=False)
            ax.set_yscale("log")
            _lean_log(ax.yaxis)
            ax.set_xlabel("trajectory step (index)")
            ax.set_ylabel("step latency (us)")
            _title(ax, f"{int(length)}-step trajectories: {title}")
            _panel_legend(ax)
    fig.suptitle("Per-step latency along trajectories (median over trajectories and m; x: failed step, a wrong or "
                 "missing answer; dashed: deadlines)")
    return fig


def soft_accuracy_vs_faces(errors: pd.DataFrame, brackets: pd.DataFrame | None, tolerance: float) -> Figure:
    """The soft-finger cone's linearization error against m: the outer and inner polyhedra's
    median with IQR and min-max bands, and the worst width of the bracket (a bound per grasp)."""
    fig, axes = _figure(6.5, 4.6)
    ax = axes[0] if isinstance(axes, (list, tuple, np.ndarray)) else axes
    colors = {"outer": "tab:blue", "inner": "tab:orange"}
    floor = 1e-16
    if errors.empty:
        _empty(ax, "no soft-contact pyramid rows with reference optima")
    else:
        for pyramid in ("outer", "inner"):
            e = errors[errors["pyramid"] == pyramid]
            if e.empty:
                continue
            _error_bands(ax, e, colors[pyramid], f"{pyramid} (2m faces per soft contact): median (bands: IQR, min-max)",
                         floor)
            b = brackets[brackets["pyramid"] == pyramid] if brackets is not None and len(brackets) else None
            if b is not None and len(b) and np.isfinite(b["worst_width"]).any():
                ax.plot(b["faces"].to_numpy(float), np.maximum(b["worst_width"].to_numpy(float), floor), "--",
                        color=colors[pyramid], lw=1.0, label=f"{pyramid}: worst bracket width (a bound)")
        ax.axhline(tolerance, color="0.3", lw=0.8, ls="-.", label=f"solver tolerance {tolerance:g}")
        _value_ticks(ax, errors["faces"])
        ax.set_yscale("log")
        _lean_log(ax.yaxis)
        ax.legend(loc="lower left", frameon=False, fontsize="small")
    ax.set_xlabel("face count m")
    ax.set_ylabel("|relative error of ||W f||| vs exact soft cone (1)")
    ax.set_title("Soft-finger cone: linearization error")
    return fig


def label_agreement(summary: pd.DataFrame) -> Figure:
    """Per n, the share of verdict rows whose winner and label the two halves of the repeats agree on."""
    fig, (ax,) = _figure(7.0, 3.2)
    share = summary["agree"] / summary["rows"]
    positions = np.arange(len(summary))
    ax.bar(positions, share, color=(0.3, 0.45, 0.7), width=0.6)
    for x, s, k, total in zip(positions, share, summary["agree"], summary["rows"], strict=True):
        ax.annotate(f"{int(k)}/{int(total)}", (x, s), xytext=(0, 2), textcoords="offset points", ha="center",
                    fontsize=8)
    ax.set_xticks(positions, [str(int(n)) for n in summary["n"]])
    ax.set_ylim(0, 1.12)
    ax.set_xlabel("contacts n")
    ax.set_ylabel("verdict rows that agree (share)")
    fig.suptitle("Verdict labels in agreement between the first and the second half of the timed repeats")
    return fig
