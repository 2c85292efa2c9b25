"""Metrics of a run: rows per (seed, epoch), ``metrics.csv`` written atomically, progress text."""
from __future__ import annotations

import csv
import io
import math
from typing import Iterable, Mapping, Sequence

import numpy as np

from lazyrl.util.files import atomic_write_bytes


def rows_from_metrics(metrics: Mapping[str, np.ndarray], seeds: Sequence[int], epoch: int) -> list[dict]:
  """One row per seed from a dict of ``(num_seeds,)`` arrays."""
  rows = []
  for i, seed in enumerate(seeds):
    row = {k: float(np.asarray(v)[i]) for k, v in sorted(metrics.items())}
    row.update(seed=int(seed), epoch=int(epoch))
    rows.append(row)
  return rows


def write_csv(path: str, rows: Iterable[Mapping[str, float]]) -> None:
  """Writes all rows (columns ``seed``, ``epoch`` then the metrics, sorted)."""
  rows = list(rows)
  keys = sorted({k for r in rows for k in r} - {"seed", "epoch"})
  buf = io.StringIO()
  w = csv.DictWriter(buf, fieldnames=["seed", "epoch"] + keys, lineterminator="\n")
  w.writeheader()
  for r in rows:
    w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
  atomic_write_bytes(path, buf.getvalue().encode())


def read_csv(path: str) -> list[dict]:
  with open(path, newline="") as f:
    return [{k: (int(v) if k in ("seed", "epoch") else float(v)) for k, v in r.items()}
            for r in csv.DictReader(f)]


def mean_se(values: Sequence[float]) -> tuple[float, float]:
  """Mean and standard error (``std / sqrt(n)``, ddof 0 as the paper's plots) over seeds."""
  v = np.asarray(values, dtype=np.float64)
  return float(v.mean()), float(v.std() / math.sqrt(len(v))) if len(v) > 1 else 0.0


def progress_text(metrics: Mapping[str, np.ndarray]) -> dict[str, str]:
  """Postfix for the progress bar: evaluation return (and success) as mean ± s.e. over seeds."""
  out = {}
  for metric, label, digits in (("eval_return", "return", 1), ("success_rate", "success", 2)):
    if metric in metrics:
      m, se = mean_se(np.asarray(metrics[metric]))
      out[label] = f"{m:.{digits}f}±{se:.{digits}f}"
  out["steps"] = f"{int(np.asarray(metrics['env_steps']).max())}"
  return out
