"""The reproduction's plots: success (or return) against preferences per task, and PAWS's success
against target n_eff."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from experiments.report import mean_2se
from experiments.repro.matrix import MAIN_ALGOS
from experiments.repro.pairing import LOCOMOTION, RETURN, variant_of
from experiments.repro.tables import groups, neff_runs


def plots(rows: list[dict], out: Path, ablation_task: str | None, pairs: int,
          stand: dict[str, str] | None = None, metaworld: bool = True) -> None:
    """Success against preferences per MetaWorld task (the runs that `stand` names, else the
    default ones), return against preferences per locomotion task (return_vs_preferences.png), and
    PAWS's success against target n_eff on `ablation_task` at `pairs` preferences (the ablation's,
    under PAWS's stopping rule there).
    `metaworld`: whether the command has MetaWorld tasks (without, no success plot)."""
    paws_variant = variant_of("paws", stand)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = groups(rows)
    tasks = sorted({t for t, _, _, _ in g})
    loco = [t for t in tasks if t in LOCOMOTION]
    if len(loco) < len(tasks) or (metaworld and not loco):
        preferences_plot(plt, g, [t for t in tasks if t not in LOCOMOTION], stand, out / "success_vs_preferences.png")
    if loco:
        preferences_plot(plt, groups(rows, RETURN), loco, stand, out / "return_vs_preferences.png", success=False)
    if ablation_task:
        pts = [(neff, *mean_2se([x for x, _ in runs.values()])[:2])
               for neff, runs in neff_runs(rows, ablation_task, pairs, paws_variant).items()]
        if pts:
            fig, ax = plt.subplots(figsize=(4.5, 3.6))
            ax.errorbar([x for x, _, _ in pts], [100 * m for _, m, _ in pts],
                        yerr=[0 if math.isnan(se) else 100 * se for _, _, se in pts], marker="o", capsize=3)
            ax.set_xscale("log")
            ax.minorticks_off()
            ax.set_xticks([x for x, _, _ in pts], [f"{x:g}" for x, _, _ in pts])
            ax.set_xlabel("target n_eff (fraction of D)")
            ax.set_ylabel("success % (max smoothed, ± 2 SE)")
            ax.set_title(f"PAWS{'' if paws_variant == 'default' else ' (Eq. 3)'}, {ablation_task}, {pairs} preferences")
            ax.set_ylim(0, 100)
            fig.tight_layout()
            fig.savefig(out / "success_vs_neff.png", dpi=110)
            plt.close(fig)


def preferences_plot(plt: Any, g: dict[tuple, list[float]], tasks: list[str], stand: dict[str, str] | None,
                     path: Path, success: bool = True) -> None:
    """One panel a task: each algorithm's metric (success %, or return) against preferences, ± 2 SE."""
    scale = 100 if success else 1
    fig, axes = plt.subplots(1, max(1, len(tasks)), figsize=(4.2 * max(1, len(tasks)), 3.6), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for algo in MAIN_ALGOS:
            pts = sorted((p, *mean_2se(v)[:2]) for (t, a, p, var), v in g.items()
                         if t == task and a == algo and var == variant_of(algo, stand))
            if pts:
                ax.errorbar([p for p, _, _ in pts], [scale * m for _, m, _ in pts],
                            yerr=[0 if math.isnan(se) else scale * se for _, _, se in pts],
                            marker="o", capsize=3, label=algo)
        ax.set_xscale("log")
        ax.minorticks_off()
        ticks = sorted({p for (t, _, p, _) in g if t == task})
        ax.set_xticks(ticks, [str(p) for p in ticks])
        ax.set_title(task)
        ax.set_xlabel("preferences")
        if success:
            ax.set_ylim(0, 100)
    axes[0][0].set_ylabel("success % (max smoothed, ± 2 SE)" if success else "return (max smoothed, ± 2 SE)")
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
