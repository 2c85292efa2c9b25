"""Learning curves: evaluation return against real environment steps, mean ± s.e. over seeds.

A run's ``curve.png`` also gets a panel of the three PDAM terms (paper Lemma 4.1, reward signs of
:mod:`lazyrl.engine.pdam`) when the run logs them (``pdam_diagnostics``).
"""
from __future__ import annotations

import io
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lazyrl.run.metrics_log import mean_se  # noqa: E402
from lazyrl.util.files import atomic_write_bytes  # noqa: E402

# One panel, three lines: the PDAM terms logged by lazyrl.engine.pdam.
PDAM_PANEL = ("pdam_disadvantage", "pdam_gap_policy", "pdam_gap_exploration")


def save_figure(fig, path: str) -> None:
  """Writes ``fig`` as a PNG to ``path`` atomically and closes it."""
  fig.tight_layout()
  buf = io.BytesIO()
  fig.savefig(buf, format="png", dpi=110)
  plt.close(fig)
  atomic_write_bytes(path, buf.getvalue())


def curve_arrays(rows: Sequence[dict], metric: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """(x, mean, s.e.) of ``metric`` per epoch; x = mean logged env steps of that epoch."""
  epochs = sorted({r["epoch"] for r in rows})
  x, mean, se = [], [], []
  for e in epochs:
    vals = np.array([r[metric] for r in rows if r["epoch"] == e and metric in r], dtype=np.float64)
    if len(vals) == 0:
      continue
    x.append(np.mean([r["env_steps"] for r in rows if r["epoch"] == e]))
    m, s = mean_se(vals)
    mean.append(m)
    se.append(s)
  return np.array(x), np.array(mean), np.array(se)


def plot_curves(path: str, rows: Sequence[dict], title: str,
                metrics: Sequence[str] = ("eval_return",), baseline: float | None = None) -> None:
  """Writes a PNG with one panel per metric (atomically).

  An entry of ``metrics`` that is a tuple of names is one panel with a line per name (e.g.
  :data:`PDAM_PANEL`).
  """
  fig, axes = plt.subplots(1, len(metrics), figsize=(5.5 * len(metrics), 4), squeeze=False)
  for ax, panel in zip(axes[0], metrics):
    names = (panel,) if isinstance(panel, str) else tuple(panel)
    for metric in names:
      x, m, se = curve_arrays(rows, metric)
      ax.plot(x, m, lw=1.8, label=title if len(names) == 1 else metric.replace("pdam_", ""))
      ax.fill_between(x, m - se, m + se, alpha=0.25)
    if baseline is not None and names == ("eval_return",):
      ax.axhline(baseline, color="k", ls="--", lw=1, label="exploration data")
    if len(names) > 1:
      ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("real environment steps")
    ax.set_ylabel(names[0].replace("_", " ") if len(names) == 1
                  else ("PDAM terms (Lemma 4.1)" if tuple(names) == PDAM_PANEL else ", ".join(names)))
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
  n_seeds = len({r["seed"] for r in rows})
  fig.suptitle(f"{title} (mean ± s.e. over {n_seeds} seed{'s' if n_seeds != 1 else ''})", fontsize=10)
  save_figure(fig, path)


def plot_runs(path: str, runs: Mapping[str, Sequence[dict]], metrics: Sequence[str], title: str,
              baselines: Mapping[str, float] | None = None) -> None:
  """Several runs on shared axes (PNG, atomically): one panel per metric, a line per run
  (mean ± s.e. over that run's seeds against its logged real env steps). ``baselines`` (run label
  -> the mean episode return of its exploration data) are dashed lines on the ``eval_return``
  panel, one per distinct value."""
  fig, axes = plt.subplots(1, len(metrics), figsize=(5.5 * len(metrics), 4), squeeze=False)
  for ax, metric in zip(axes[0], metrics):
    for label, rows in runs.items():
      x, m, se = curve_arrays(rows, metric)
      if len(x):
        n = len({r["seed"] for r in rows})
        ax.plot(x, m, lw=1.8, marker="o", ms=3, label=f"{label} ({n} seeds)")
        ax.fill_between(x, m - se, m + se, alpha=0.2)
    if metric == "eval_return" and baselines:
      owners: dict[float, list[str]] = {}
      for label, value in baselines.items():
        owners.setdefault(float(f"{value:.4g}"), []).append(label)
      for value, labels in owners.items():
        ax.axhline(value, color="k", ls="--", lw=1,
                   label="exploration data" + ("" if len(owners) == 1 else f" of {', '.join(labels)}"))
    ax.set_xlabel("real environment steps (as logged)")
    ax.set_ylabel(metric.replace("_", " "))
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
  fig.suptitle(f"{title} (mean ± s.e. over seeds)", fontsize=10)
  save_figure(fig, path)
