"""Figure 2 (a)–(e) panels from a :func:`~lazyrl.exact.experiments.run_domain` result.

Every curve is the mean ± standard error (std/√n_seeds) over seeds against real-world samples.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

LABELS = {"sysid": "SysID", "lamps": "LAMPS", "lamps-mm": "LAMPS-MM"}
COLORS = {"sysid": "tab:blue", "lamps": "tab:red", "lamps-mm": "tab:red", "expert": "k"}


def mean_se(values):
  """Mean and standard error over seeds (axis 0)."""
  v = np.asarray(values, dtype=float)
  return v.mean(0), v.std(0) / np.sqrt(v.shape[0])


def _curve(ax, x, values, label, color, log=False, **kw):
  m, se = mean_se(values)
  lo = np.maximum(m - se, m * 1e-3) if log else m - se
  ax.plot(x, m, label=label, color=color, **kw)
  ax.fill_between(x, lo, m + se, color=color, alpha=0.2, linewidth=0)


def _finish(fig, ax, path, xlabel, ylabel, title):
  ax.set_xlabel(xlabel)
  ax.set_ylabel(ylabel)
  ax.set_title(title)
  ax.legend()
  ax.grid(alpha=0.3)
  fig.tight_layout()
  fig.savefig(path, dpi=120)
  plt.close(fig)
  return path


def _new():
  return plt.subplots(figsize=(5.0, 3.6))


def helicopter_panels(result: dict, out_dir: str):
  """Fig. 2 (a) real-world cost, (b) cumulative LQR calls, (c) cost in the learned model."""
  x, s = np.asarray(result["samples"]), result["series"]
  paths = []
  fig, ax = _new()
  for algo in ("lamps", "sysid"):
    _curve(ax, x, s[f"{algo}/real_cost"], LABELS[algo], COLORS[algo])
  ax.axhline(result["expert"]["real_cost"], color="k", ls="--", label="Expert")
  tail = np.concatenate([mean_se(s[f"{a}/real_cost"])[0][1:] for a in ("lamps", "sysid")])
  ax.set_ylim(min(52.0, tail.min() - 0.2), max(56.0, min(tail.max() + 0.5, 60.0)))
  paths.append(_finish(fig, ax, os.path.join(out_dir, "helicopter_real_cost.png"), "real-world samples",
                       "real-world cost", "Helicopter: real-world cost"))
  fig, ax = _new()
  for algo in ("lamps", "sysid"):
    _curve(ax, x, s[f"{algo}/lqr_calls"], LABELS[algo], COLORS[algo])
  paths.append(_finish(fig, ax, os.path.join(out_dir, "helicopter_lqr_calls.png"), "real-world samples",
                       "cumulative LQR calls", "Helicopter: computation"))
  fig, ax = _new()
  for algo in ("lamps", "sysid"):
    _curve(ax, x, s[f"{algo}/model_cost"], LABELS[algo], COLORS[algo])
  _curve(ax, x, s["sysid/expert_model_cost"], "Expert", COLORS["expert"], ls="--")
  tail = np.concatenate([mean_se(s[k])[0][1:] for k in ("lamps/model_cost", "sysid/model_cost",
                                                          "sysid/expert_model_cost")])
  ax.set_ylim(min(50.0, tail.min() - 0.2), max(56.0, min(tail.max() + 0.5, 60.0)))
  paths.append(_finish(fig, ax, os.path.join(out_dir, "helicopter_model_cost.png"), "real-world samples",
                       "cost in the learned model", "Helicopter: cost in the model"))
  return paths


def widetree_panels(result: dict, out_dir: str):
  """Fig. 2 (d): probability of each model under Hedge, SysID vs LAMPS-MM."""
  x, s = np.asarray(result["samples"]), result["series"]
  fig, ax = _new()
  for algo in ("lamps-mm", "sysid"):
    _curve(ax, x, s[f"{algo}/p_good"], f"{LABELS[algo]}: P(M good)", COLORS[algo])
    _curve(ax, x, s[f"{algo}/p_bad"], f"{LABELS[algo]}: P(M bad)", COLORS[algo], ls="--")
  ax.set_ylim(-0.02, 1.02)
  return [_finish(fig, ax, os.path.join(out_dir, "widetree_p_good.png"), "real-world interactions",
                  "probability of model", "WideTree: Hedge weights")]


def lds_panels(result: dict, out_dir: str):
  """Fig. 2 (e): LDS real-world cost on a log axis."""
  x, s = np.asarray(result["samples"]), result["series"]
  fig, ax = _new()
  for algo in ("lamps-mm", "sysid"):
    _curve(ax, x, s[f"{algo}/real_cost"], LABELS[algo], COLORS[algo], log=True)
  ax.axhline(result["expert"]["real_cost"], color="k", ls="--", label="Expert")
  ax.set_yscale("log")
  return [_finish(fig, ax, os.path.join(out_dir, "lds_real_cost.png"), "real-world samples",
                  "real-world cost", "LDS: real-world cost")]


PANELS = {"helicopter": helicopter_panels, "widetree": widetree_panels, "lds": lds_panels}
