"""The experiments' figures: Figure 2 (score per true preference) and the learning curves, from runs.csv rows.

The only part of the report that touches matplotlib (with the non-interactive Agg backend); each
figure is saved atomically as a PNG (`save_figure`).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pastel_lite.atomic_files import write_atomic
from pastel_lite.envs import ENV_IDS


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure2(rows: Sequence[dict], envs: Sequence[str] = ENV_IDS) -> Any:
    """Return Figure 2: PASTEL's and VIPER's mean score per true preference (β = 10), one panel per env."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(envs), 1, figsize=(11, 3.2 * len(envs)), squeeze=False)
    for ax, env_id in zip(axes[:, 0], envs):
        for shift, method in ((-0.2, "PASTEL"), (0.2, "VIPER")):
            by_theta: dict[int, list[float]] = {}
            for r in rows:
                if (r["env"], r["method"], r["regime"]) == (env_id, method, "beta10"):
                    by_theta.setdefault(int(r["theta_index"]), []).append(float(r["score"]))
            if by_theta:
                idx = np.array(sorted(by_theta))
                ax.bar(idx + shift, [np.mean(by_theta[i]) for i in idx], width=0.4, label=method)
        ax.set(
            title=f"{env_id}: normalised score per true preference (β = 10)",
            xlabel="true preference index",
            ylabel="score",
            ylim=(0, 1.05),
        )
        ax.legend(loc="lower right")
    fig.tight_layout()
    return fig


def curves_figure(stats: dict, envs: Sequence[str] = ENV_IDS) -> Any:
    """Return the learning curves of `summarize`'s `stats` (β = 10): mean score and cosine per query."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, len(envs), figsize=(6 * len(envs), 7), squeeze=False)
    for col, env_id in enumerate(envs):
        for (e, method, regime), s in sorted(stats.items()):
            if e != env_id or regime != "beta10" or s["curve"] is None:
                continue
            c = s["curve"]
            if method == "VIPER":
                axes[0, col].axhline(c[0], color="gray", ls="--", label="VIPER")
            else:
                axes[0, col].plot(np.arange(1, len(c) + 1), c, label=method)
            if s["cosine"] is not None:
                axes[1, col].plot(np.arange(1, len(s["cosine"]) + 1), s["cosine"], label=method)
        axes[0, col].set(
            title=f"{env_id}: score of the current recommendation", xlabel="query", ylabel="mean score"
        )
        axes[1, col].set(title="mean cosine(estimate, true θ)", xlabel="query", ylabel="cosine")
        axes[0, col].legend(fontsize=7)
        axes[1, col].legend(fontsize=7)
    fig.tight_layout()
    return fig


def save_figure(fig: Any, path: Path) -> None:
    """Write `fig` to `path` as a PNG (120 dpi) atomically, then close it."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120)
    write_atomic(path, buffer.getvalue())
    _pyplot().close(fig)
