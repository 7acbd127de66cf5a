"""Figures of the pipeline (PNG, matplotlib's Agg backend: no display needed)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from mexfdi.fileio import atomic_path


def _save(fig: Any, path: str | os.PathLike[str]) -> None:
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)


def vaf_vs_order(
    rows: Sequence[Mapping[str, Any]], title: str, path: str | os.PathLike[str]
) -> None:
    """VAF (one-step prediction, identification and validation) and PPCRE against order.

    ``rows`` are the order-sweep rows of one model set (:data:`mexfdi.stages.models.SWEEP_COLUMNS`).
    """
    order = np.array([r["order"] for r in rows])
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for key, label, style in (
        ("vaf_pred_ident_pct", "VAF ident (1-step)", "o-"),
        ("vaf_pred_valid_pct", "VAF valid (1-step)", "s-"),
        ("ppcre_valid_pct", "PPCRE valid", "^--"),
    ):
        ax.plot(order, [r[key] for r in rows], style, ms=3, label=label)
    sel = [r["order"] for r in rows if int(r["selected"])]
    for s in sel:
        ax.axvline(s, color="k", lw=0.8, ls=":", label=f"selected order {s}")
    ax.set_xlabel("model order")
    ax.set_ylabel("%")
    finite = [r[k] for r in rows for k in ("vaf_pred_valid_pct", "ppcre_valid_pct")
              if np.isfinite(r[k])]
    if finite:
        ax.set_ylim(max(min(finite) - 5.0, -100.0), 101.0)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, path)


def singular_values(
    sv: NDArray[np.float64], selected: int, title: str, path: str | os.PathLike[str]
) -> None:
    """Singular values of the subspace projection (log scale), the selected order marked."""
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    if sv.size:
        k = np.arange(1, sv.size + 1)
        ax.semilogy(k, sv / sv[0], "o-", ms=3)
        ax.axvline(selected, color="k", lw=0.8, ls=":", label=f"selected order {selected}")
        ax.legend(fontsize=8)
        ax.set_xlabel("index")
        ax.set_ylabel("σ_k / σ_1")
    else:
        ax.text(0.5, 0.5, "no subspace step for this method", ha="center", va="center")
        ax.set_axis_off()
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    _save(fig, path)


def tradeoff(rows: Sequence[Mapping[str, Any]], kind: str, chosen: float, title: str,
             path: str | os.PathLike[str]) -> None:
    """False-alarm, missed-fault and wrong-isolation rates and detection delay against a
    threshold parameter, the tuned value marked."""
    p = np.array([r["parameter"] for r in rows])
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for key, label in (("false_alarm_rate", "false alarm"), ("missed_fault_rate", "missed fault"),
                       ("wrong_isolation_rate", "wrong isolation")):
        ax.plot(p, [r[key] for r in rows], "-", label=label)
    ax.set_xlabel("th" if kind == "th" else "σ")
    ax.set_ylabel("rate")
    ax.set_ylim(-0.02, 1.02)
    ax.axvline(chosen, color="k", lw=0.8, ls=":", label=f"tuned {chosen:g}")
    ax2 = ax.twinx()
    ax2.plot(p, [r["mean_detection_time"] for r in rows], "--", color="tab:purple",
             label="mean detection time")
    ax2.set_ylabel("mean detection time, s")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=8, loc="center right")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    _save(fig, path)


def residual_traces(
    traces: Mapping[str, tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                               float | None]],
    names: Sequence[str],
    title: str,
    path: str | os.PathLike[str],
) -> None:
    """One detector's selected residuals against their thresholds, one panel per fault case.

    ``traces`` maps a case name to ``(time (samples,) s, residuals (samples, s), thresholds
    (s,), onset s or None)``; ``names`` are the s residual names. Each residual is drawn with
    its threshold (dashed, same colour); the fault onset is a dotted vertical line.
    """
    cases = list(traces)
    # Two columns of panels once there are more than three, the figure at most about
    # 990 × 860 px: Snakemake's report centres an image in the window without scaling it,
    # so a taller one loses its top (title, first panel) in a 1000-px window.
    ncols = 1 if len(cases) <= 3 else 2
    nrows = max(1, -(-len(cases) // ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(9.0, min(1.7 * nrows + 0.4, 7.0)),
                             sharex=True, squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, case in zip(axes.flat, cases, strict=False):
        t, r, th, onset = traces[case]
        for j, name in enumerate(names):
            c = colors[j % len(colors)]
            ax.plot(t, r[:, j], color=c, lw=0.7, label=name)
            if np.isfinite(th[j]):
                ax.axhline(th[j], color=c, lw=0.8, ls="--")
        if onset is not None:
            ax.axvline(onset, color="k", lw=0.8, ls=":", label="onset")
        ax.set_title(case, fontsize=8, loc="left", pad=2)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(cases):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("time, s", fontsize=8)
    # One legend for every panel, below them: over a panel it hides the traces.
    handles: dict[str, Any] = {}
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.02, 1, 1))
    fig.legend(list(handles.values()), list(handles), loc="upper center",
               bbox_to_anchor=(0.5, 0.0), fontsize=6, ncol=min(5, max(1, len(handles))),
               frameon=False)
    _save(fig, path)


def detection_times(
    outcomes: Sequence[Mapping[str, Any]], detector: str, setting: str,
    path: str | os.PathLike[str],
) -> None:
    """Distribution of the detection times per fault case (box plot, log scale) of one
    detector and threshold setting, over every fault time and Monte-Carlo run."""
    rows = [o for o in outcomes if o["detector"] == detector and o["setting"] == setting
            and o["fault_case"] != "None" and o["detected"]]
    cases = sorted({o["fault_case"] for o in rows})
    data = [[max(o["detection_time"], 0.05) for o in rows if o["fault_case"] == c] for c in cases]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    if data:
        ax.boxplot(data, tick_labels=cases, showfliers=True)
        ax.set_yscale("log")
        ax.tick_params(axis="x", labelrotation=20)
    ax.set_ylabel("detection time, s (0 shown at 0.05)")
    ax.set_title(f"{detector} detector, {setting}: detection time over all runs")
    ax.grid(alpha=0.3, which="both")
    _save(fig, path)
