"""The report's section "Does it hold?": a ``graspbench simulate --out`` document (rows and per-grasp
records, see ``runners.simulate``) as tables and a figure. Reads only the document (the report
imports neither the runners nor the methods)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from .figures import render_png
from .formats import _missing
from .render import Figure, Section, Table, Text

TITLE = "13. Does it hold? The answers closed-loop in MuJoCo"


def setting_label(method: str, options: Mapping[str, Any]) -> str:
    return method if not options else f"{method} {options.get('pyramid')} m={options.get('faces')}"


def _rate(held: int, commanded: int) -> str:
    return "-" if not commanded else f"{held}/{commanded} ({held / commanded:.0%})"


def _num(digits: int) -> Any:
    def fmt(value: object) -> str:
        return "-" if _missing(value) else f"{float(value):.{digits}f}"

    return fmt


def hold_table(rows: Sequence[Mapping[str, Any]]) -> pd.DataFrame:
    """Per method setting and contact model: held / commanded at each safety factor."""
    frame = pd.DataFrame([{**r, "setting": setting_label(r["method"], r["options"])} for r in rows])
    out = []
    for (setting, model), group in frame.groupby(["setting", "contact_model"], sort=False):
        entry: dict[str, Any] = {"method": setting, "contact model": model}
        for r in group.sort_values("safety", ascending=False).itertuples():
            entry[f"s = {r.safety:g}"] = _rate(int(r.held), int(r.predicted_feasible))
        out.append(entry)
    return pd.DataFrame(out)


def confusion_table(rows: Sequence[Mapping[str, Any]], safety: float, model: str) -> pd.DataFrame:
    chosen = [r for r in rows if r["safety"] == safety and r["contact_model"] == model]
    return pd.DataFrame(
        [
            {
                "method": setting_label(r["method"], r["options"]),
                "feasible, held": r["feasible_held"],
                "feasible, dropped": r["feasible_dropped"],
                "infeasible or not solved, baseline held": r["infeasible_held"],
                "infeasible or not solved, baseline dropped": r["infeasible_dropped"],
            }
            for r in chosen
        ]
    )


def forces_table(grasps: Sequence[Mapping[str, Any]], safety: float) -> pd.DataFrame:
    """Realized against commanded, per method setting and contact model at one safety factor."""
    frame = pd.DataFrame([g for g in grasps if g["safety"] == safety and g["commanded"]])
    if frame.empty:
        return frame
    frame["setting"] = [setting_label(m, o) for m, o in zip(frame["method"], frame["options"], strict=True)]
    out = []
    for (setting, model), group in frame.groupby(["setting", "contact_model"], sort=False):
        held = group[group["held"]]
        out.append(
            {
                "method": setting,
                "contact model": model,
                "median force error (held)": held["force_error"].median(),
                "median margin commanded": group["commanded_margin"].median(),
                "median margin realized (held)": held["realized_margin"].median(),
                "commanded below 0 margin": f"{int((group['commanded_margin'] < -1e-9).sum())}/{len(group)}",
                "median drift mm": 1e3 * group["drift_m"].median(),
            }
        )
    return pd.DataFrame(out)


def _draw(rows: Sequence[Mapping[str, Any]]) -> Any:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.4), sharey=True)
    frame = pd.DataFrame([{**r, "setting": setting_label(r["method"], r["options"])} for r in rows])
    settings = list(dict.fromkeys(frame["setting"]))
    cmap = plt.get_cmap("tab10")
    for ax, model in zip(axes, ("scene", "elliptic"), strict=True):
        for k, setting in enumerate(settings):
            part = frame[(frame["setting"] == setting) & (frame["contact_model"] == model)].sort_values("safety")
            if part.empty:
                continue
            rate = [np.nan if not f else h / f for h, f in zip(part["held"], part["predicted_feasible"], strict=True)]
            style = "--" if "margin" in setting else "-"
            ax.plot(part["safety"], rate, style, marker="o", ms=3, color=cmap(k % 10), label=setting)
        ax.set_title("the scene's contact model" if model == "scene" else "elliptic cones", fontsize=9)
        ax.set_xlabel("safety factor s (solved at mu s)")
        ax.set_xticks(sorted(set(frame["safety"])))
        ax.invert_xaxis()
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("held / commanded")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncols=3, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.18, 1, 1))
    return fig


def simulate_section(document: Mapping[str, Any] | None, anchor: str = "simulation") -> Section:
    """The section from one ``simulate --out`` document (None: a note on how to make one)."""
    s = Section(anchor, TITLE)
    if not document:
        return s.add(Text("This report has no simulation run ('graspbench simulate --set NAME --out FILE', then "
                          "'graspbench report RUN --simulation FILE')."))  # fmt: skip
    rows, grasps, settings = document["rows"], document["grasps"], document.get("settings", {})
    n = rows[0]["grasps"] if rows else 0
    s.add(Text(
        f"Set {document.get('set')}: {n} settled grasp states, each solved at mu s (and mu_t s) through the "
        "runner's judged path; only an answer the check calls optimal is commanded, as finger joint torques "
        "tau = J_c^T f with gravity and bias compensated and the finger servos off (contacts on the palm are "
        "passive; the wrist keeps its servo). The problem's disturbance acts on the object for "
        f"{settings.get('hold_s')} s; held: it moved less than {1e3 * float(settings.get('drift_m', 0)):g} mm and "
        f"turned less than {settings.get('drift_rad')} rad. MuJoCo {settings.get('mujoco')}; torsion "
        f"{'on' if settings.get('torsion', True) else 'off (point contacts)'}; joint-torque limits "
        f"{'in the problem' if settings.get('torque_limits') else 'not in the problem (torques applied unlimited)'}."
    ))  # fmt: skip
    s.add(
        Text(
            "What it does not show: whether a real hand holds (one simulator, one contact model per run, "
            "soft contacts that let a grasp creep), the controller's effect (the torques are constant, computed "
            "once at the settled state, without feedback on the object), or time: no answer is timed here."
        )
    )
    s.add(Table("simulate-hold", hold_table(rows)))
    rates = [r["held"] / r["predicted_feasible"] for r in rows if r["predicted_feasible"]]
    if rates:
        fig = Figure("simulate-hold", render_png(_draw, rows),
                     "Held / commanded against the safety factor (dashed: the margin objective).")  # fmt: skip
        s.add(fig)
    s.add(
        Text(
            "Confusion at s = 1 with the scene's own contact model: predicted feasible (the checked answer "
            "was commanded) against held; the grasps a method did not command are counted by the baseline "
            "(the scene's own servos at their recorded targets under the same disturbance)."
        )
    )
    s.add(Table("simulate-confusion", confusion_table(rows, 1.0, "scene")))
    forces = forces_table(grasps, 1.0)
    s.add(
        Text(
            "Realized against commanded forces at s = 1 (mj_contactForce at the end, summed onto the problem's "
            "contacts; error ||f_real - f_cmd|| / ||f_cmd|| over the actuated contacts of the held grasps); "
            "the margin is min_i mu_i (fn_i - sqrt(||ft_i||^2 / mu_i^2 + tn_i^2 / mu_t,i^2)) / ||f|| at the true "
            "mu and mu_t (mu fn - ||ft|| for a point contact), over the contacts that carry force. The joint "
            "torques set only the part of f the fingers can push (J_c^T f); the rest settles as the contacts find "
            "their equilibrium, with the palm's passive contacts taking the load instead."
        )
    )
    formats = {c: _num(3) for c in forces.columns if c.startswith("median")}
    s.add(Table("simulate-forces", forces, formats=formats))
    return s


__all__ = ["TITLE", "confusion_table", "forces_table", "hold_table", "simulate_section"]
