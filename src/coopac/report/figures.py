"""A report's figures: learning curves per method and env, performance profiles."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from coopac import paper, stats
from coopac.methods.constants import env_family
from coopac.report.runs import VARIANT_NAMES, Run, title, variant_name
from coopac.report.tables import shown


def learning_curves(runs: list[Run], path: str, algo: str) -> bool:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mine = [r for r in runs if r.algo == algo and r.evals]
    envs = sorted({r.env for r in mine})
    if not envs:
        return False

    def order(label):  # by configuration, the base method first, then the variants in the paper's order
        coop, pairs, tag, coop_tag = label
        return (
            tag,
            list(VARIANT_NAMES).index(coop) if coop in VARIANT_NAMES else len(VARIANT_NAMES),
            pairs or 0,
            coop,
            coop_tag,
        )

    def label_of(r):
        return (r.coop, r.pairs, r.tag, r.coop_tag)

    # one colour per variant in every panel, so a variant missing from one env does not shift the others
    colours = {label: f"C{k % 10}" for k, label in enumerate(sorted({label_of(r) for r in mine}, key=order))}
    published = False
    fig, axes = plt.subplots(1, len(envs), figsize=(4.2 * len(envs), 3.4), squeeze=False)
    for ax, env in zip(axes[0], envs):
        by_label = defaultdict(list)
        for r in mine:
            if r.env == env:
                by_label[label_of(r)].append(r)
        for label, every in sorted(by_label.items(), key=lambda kv: order(kv[0])):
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
                ax.errorbar(
                    [step],
                    [ref_mean],
                    yerr=[ref_std],
                    fmt="s",
                    ms=4,
                    capsize=3,
                    color=line.get_color(),
                    markerfacecolor="white",
                    label=f"{name}: {text}",
                )
        ax.set_title(env)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("evaluation return")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    squares = "\nsquares: published mean ± std" if published else ""
    fig.suptitle(f"{title(algo)}: mean over seeds; band: 95% bootstrap interval of the mean{squares}", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def profile_plot(agg: dict, path: str) -> bool:
    if not agg.get("profiles"):
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.0, 3.6))
    taus, bands = agg["profiles"]["taus"], agg["profiles"].get("bands", {})
    for coop, curve in agg["profiles"]["curves"].items():
        (line,) = ax.plot(taus, curve, label=VARIANT_NAMES.get(coop, coop).format(X="X"))
        if coop in bands:
            ax.fill_between(taus, bands[coop][0], bands[coop][1], alpha=0.2, color=line.get_color())
    if agg["normalise"] == "base":
        ax.axvline(1.0, color="grey", lw=0.8, ls="--")
    ax.set_title("Performance profiles (band: 95% stratified-bootstrap interval)", fontsize=8)
    xlabel = {
        "base": "score τ (random policy 0, base method 1)",
        "minmax": "score τ (min-max per env)",
        "none": "final return τ",
    }
    ax.set_xlabel(xlabel.get(agg["normalise"], "score τ"))
    ax.set_ylabel("fraction of runs with score > τ")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True
