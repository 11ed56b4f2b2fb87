"""A report's figures: learning curves per method and env, performance profiles; at print resolution
(300 dpi, a panel a paper column wide), every line named by its method."""

from __future__ import annotations

import textwrap
from collections import defaultdict

import numpy as np

from coopac import paper, stats
from coopac.methods.constants import env_family
from coopac.report.runs import Run, title, variant_label, variant_name, variant_rank
from coopac.report.tables import shown

DPI = 300
PANEL = (3.4, 2.8)  # inches: one panel per env, a paper column wide


def _curve_order(label):
    """Curves by configuration: the base method first, then the variants in the paper's order."""
    coop, pairs, tag, coop_tag = label
    return (tag, variant_rank(coop), pairs or 0, coop, coop_tag)


def _curve_label(r: Run) -> tuple:
    return (r.coop, r.pairs, r.tag, r.coop_tag)


def learning_curves(runs: list[Run], path: str, algo: str) -> bool:
    """``algo``'s curves, one panel per env: the mean over seeds with a 95% bootstrap band and the paper's
    published points (squares). False where no run of ``algo`` has an evaluation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mine = [r for r in runs if r.algo == algo and r.evals]
    envs = sorted({r.env for r in mine})
    if not envs:
        return False
    # one colour per variant in every panel, so a variant missing from one env does not shift the others
    labels = sorted({_curve_label(r) for r in mine}, key=_curve_order)
    colours = {label: f"C{k % 10}" for k, label in enumerate(labels)}
    fig, axes = plt.subplots(1, len(envs), figsize=PANEL, squeeze=False)
    published = False
    for ax, env in zip(axes[0], envs):
        published |= _curve_panel(ax, [r for r in mine if r.env == env], env, algo, colours)
    handles: dict = {}
    for ax in axes[0]:
        for h, text in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(text, h)
    ncol = max(1, min(len(envs), len(handles)))
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=ncol, fontsize=6, frameon=False)
    squares = "; squares: published mean ± std (shifted left where several share a step)" if published else ""
    text = f"{title(algo)}: mean over seeds; band: 95% bootstrap interval of the mean{squares}"
    fig.suptitle(textwrap.fill(text, 70 * len(envs)), fontsize=6)
    rows = -(-len(handles) // ncol)
    height = PANEL[1] + 0.12 * rows + 0.3
    fig.set_size_inches(PANEL[0] * len(envs), height)
    fig.tight_layout(rect=(0, (0.12 * rows + 0.05) / height, 1, 1))
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return True


def _curve_panel(ax, runs: list[Run], env: str, algo: str, colours: dict) -> bool:
    """One env's panel; True where it shows a published point."""
    by_label = defaultdict(list)
    for r in runs:
        by_label[_curve_label(r)].append(r)
    published = False
    marked: dict = defaultdict(int)  # published points per step so far: each next one moves left
    for label, every in sorted(by_label.items(), key=lambda kv: _curve_order(kv[0])):
        coop = label[0]
        members = shown(every)  # as the table's cells
        steps = sorted(set.intersection(*[{s for s, _ in r.evals} for r in members]))
        if not steps:
            continue
        curves = np.array([[dict(r.evals)[s] for s in steps] for r in members])
        mean, lo, hi = stats.bootstrap_mean_band(curves)
        name = variant_name(algo, *label)
        seeds = f"{len(members)} seed" + ("s" if len(members) > 1 else "")
        seeds += f", +{len(every) - len(members)} going" if len(every) > len(members) else ""
        (line,) = ax.plot(steps, mean, label=f"{name} ({seeds})", color=colours[label])
        if len(members) > 1:
            ax.fill_between(steps, lo, hi, alpha=0.2, color=line.get_color())
        budget = max(r.steps for r in members)
        for step, ref_mean, ref_std, text in paper.curve_points(algo, coop, env_family(env), budget):
            published = True
            shift = 0.025 * budget * marked[step]  # several variants' points at one step stay apart
            marked[step] += 1
            ax.errorbar(
                [step - shift],
                [ref_mean],
                yerr=[ref_std],
                fmt="s",
                ms=4,
                capsize=3,
                color=line.get_color(),
                markerfacecolor="white",
                label=f"{name}: {text}",
            )
    ax.set_title(env, fontsize=8)
    ax.set_xlabel("environment steps", fontsize=7)
    ax.set_ylabel("evaluation return", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.xaxis.get_offset_text().set_fontsize(6)
    ax.grid(alpha=0.3)
    return published


def profile_plot(agg: dict, path: str) -> bool:
    if not agg.get("profiles"):
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=PANEL)
    taus, bands = agg["profiles"]["taus"], agg["profiles"].get("bands", {})
    methods = sorted({algo for _, algo in agg["tasks"]})
    x = title(methods[0]) if len(methods) == 1 else "X"
    for coop, curve in agg["profiles"]["curves"].items():
        (line,) = ax.plot(taus, curve, label=variant_label(coop, x))
        if coop in bands:
            ax.fill_between(taus, bands[coop][0], bands[coop][1], alpha=0.2, color=line.get_color())
    if agg["normalise"] == "base":
        ax.axvline(1.0, color="grey", lw=0.8, ls="--")
    over = f"X = {', '.join(title(m) for m in methods)}; " if len(methods) > 1 else ""
    ax.set_title(f"Performance profiles ({over}band: 95% stratified-bootstrap interval)", fontsize=7)
    xlabel = {
        "base": "score τ (random policy 0, base method 1)",
        "minmax": "score τ (min-max per env)",
        "none": "final return τ",
    }
    ax.set_xlabel(xlabel.get(agg["normalise"], "score τ"), fontsize=7)
    ax.set_ylabel("fraction of runs with score > τ", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.legend(fontsize=6)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return True
