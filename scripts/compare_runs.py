#!/usr/bin/env python
"""Side-by-side summary of several ``scripts/train.py`` runs: a table and one plot.

    python scripts/compare_runs.py results/lamps-mm/halfcheetah-* --out results/lamps-mm/halfcheetah
    python scripts/compare_runs.py A B --metric eval_return --metric success_rate --out DIR

Every run folder needs ``config.json`` and ``metrics.csv`` (what ``train.py`` writes after each
epoch). Writes ``DIR/compare.md``: per run, the epochs every seed finished, the logged env steps,
each metric (mean ± s.e. over seeds) at the **last epoch all runs finished** (the fair comparison:
same number of epochs) and at the run's own last epoch, and its best epoch; and ``DIR/compare.png``
(a panel per metric, a line per run). The PDAM terms are added when every run logged them.
"""
from __future__ import annotations

import json
import os
import sys

import numpy as np

from lazyrl.run import metrics_log as lzlog
from lazyrl.run import plotting
from lazyrl.run.cli import ArgumentParser
from lazyrl.util.files import atomic_write_bytes

PDAM = plotting.PDAM_PANEL


class UsageError(Exception):
  pass


def load_run(path: str) -> tuple[str, dict, list[dict]]:
  """(label, config.json, metrics rows of the epochs every seed finished) of one run folder."""
  if not os.path.isdir(path):
    raise UsageError(f"{path!r} is not a run folder")
  try:
    with open(os.path.join(path, "config.json")) as f:
      meta = json.load(f)
    rows = lzlog.read_csv(os.path.join(path, "metrics.csv"))
  except FileNotFoundError as e:
    raise UsageError(f"{path!r}: no {os.path.basename(e.filename)} (not a train.py run folder)") from None
  except (json.JSONDecodeError, ValueError, KeyError) as e:
    raise UsageError(f"{path!r}: unreadable config.json or metrics.csv ({e})") from None
  cfg = meta.get("config") if isinstance(meta, dict) else None
  if not isinstance(cfg, dict) or "algo" not in cfg or "env" not in cfg:
    raise UsageError(f"{path!r}: config.json has no config.algo / config.env")
  if not rows:
    raise UsageError(f"{path!r}: metrics.csv has no finished epoch")
  seeds = {r["seed"] for r in rows}
  full = [e for e in sorted({r["epoch"] for r in rows}) if {r["seed"] for r in rows if r["epoch"] == e} == seeds]
  rows = [r for r in rows if r["epoch"] in set(full)]
  n = (meta.get("exploration") or {}).get("count")
  label = cfg["algo"] + (f" ({n} expl.)" if n and cfg["env"] == "pointmaze" else "")
  return label, meta, rows


def _at(rows: list[dict], epoch: int, metric: str) -> tuple[float, float] | None:
  vals = [r[metric] for r in rows if r["epoch"] == epoch and metric in r]
  return lzlog.mean_se(vals) if vals else None


def _ms(x: tuple[float, float] | None) -> str:
  return "—" if x is None else f"{x[0]:.4g} ± {x[1]:.2g}"


def summary(runs: dict[str, list[dict]], metrics: list[str], best: bool = True) -> str:
  common = min(max(r["epoch"] for r in rows) for rows in runs.values())
  head = ["run", "seeds", "epochs done", "env steps (logged)"]
  for m in metrics:
    head += [f"{m} @ epoch {common} (common)", f"{m} @ own last"] + ([f"best epoch mean {m}"] if best else [])
  lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
  for label, rows in runs.items():
    last = max(r["epoch"] for r in rows)
    steps = np.mean([r["env_steps"] for r in rows if r["epoch"] == last])
    cells = [label, str(len({r["seed"] for r in rows})), str(last + 1), f"{steps:.0f}"]
    for m in metrics:
      per_epoch = {e: _at(rows, e, m) for e in sorted({r["epoch"] for r in rows})}
      top = max(((e, v) for e, v in per_epoch.items() if v is not None), key=lambda t: t[1][0], default=None)
      cells += [_ms(_at(rows, common, m)), f"{_ms(per_epoch[last])} (epoch {last})"]
      if best:
        cells.append("—" if top is None else f"{top[1][0]:.4g} (epoch {top[0]})")
    lines.append("| " + " | ".join(cells) + " |")
  return "\n".join(lines) + f"\n\nEpochs are 0-based; 'common' is epoch {common}, the last one every run finished.\n"


def main(argv=None) -> int:
  p = ArgumentParser(prog="compare_runs.py", description=__doc__.split("\n\n")[0])
  p.add_argument("runs", nargs="+", help="run folders (config.json + metrics.csv)")
  p.add_argument("--metric", action="append", help="metric to compare (default eval_return; repeatable)")
  p.add_argument("--out", required=True, help="folder for compare.md and compare.png")
  p.add_argument("--title", default=None)
  args = p.parse_args(argv)
  try:
    runs: dict[str, list[dict]] = {}
    envs = set()
    for path in args.runs:
      label, meta, rows = load_run(path)
      if label in runs:
        label = f"{label} [{os.path.basename(os.path.normpath(path))}]"
      runs[label] = rows
      envs.add(meta["config"]["env"])
    if len(envs) > 1:
      raise UsageError(f"runs of different envs ({', '.join(sorted(envs))}); compare one env at a time")
    metrics = args.metric or ["eval_return"]
    for m in metrics:
      missing = [l for l, rows in runs.items() if m not in rows[0]]
      if missing:
        raise UsageError(f"metric {m!r} is not in the metrics.csv of {', '.join(missing)}; "
                         f"valid choices: {', '.join(sorted(k for k in rows[0] if k not in ('seed', 'epoch')))}")
    if os.path.exists(args.out) and not os.path.isdir(args.out):
      raise UsageError(f"--out {args.out!r} is not a directory")
  except UsageError as e:
    print(f"compare_runs.py: error: {e}", file=sys.stderr)
    return 2
  os.makedirs(args.out, exist_ok=True)
  (env,) = envs
  title = args.title or env
  text = f"# {title}: " + ", ".join(runs) + "\n\n" + summary(runs, metrics)
  with_pdam = all(all(k in rows[0] for k in PDAM) for rows in runs.values())
  if with_pdam:
    text += "\nPDAM terms (paper Lemma 4.1, reward signs), same epochs:\n\n" + summary(runs, list(PDAM), best=False)
  atomic_write_bytes(os.path.join(args.out, "compare.md"), text.encode())
  plotting.plot_runs(os.path.join(args.out, "compare.png"), runs, metrics + (list(PDAM) if with_pdam else []), title)
  print(text)
  print(f"wrote {os.path.join(args.out, 'compare.md')} and compare.png")
  return 0


if __name__ == "__main__":
  sys.exit(main())
