"""Side-by-side summary of several ``scripts/train.py`` runs: tables and one plot.

    python scripts/compare_runs.py results/lamps-mm/halfcheetah-* --out results/lamps-mm/halfcheetah
    python scripts/compare_runs.py A B --metric eval_return --metric success_rate --out DIR
    python scripts/compare_runs.py A B --at-steps 50000 100000 200000 --out DIR

Every run folder needs ``config.json`` and ``metrics.csv`` (what ``train.py`` writes after each
epoch). Folders of one experiment (config.json equal but for the per-process entries of
:data:`PER_PROCESS_KEYS` and :data:`PER_PROCESS_EXPLORATION_KEYS`, e.g. one algorithm's seeds run
as ``--seed 0 --seeds 2`` and ``--seed 2 --seeds 3``) are merged into one entry holding the union of their seeds; a seed in two
of them is an error. Folders of one algorithm with different configs stay apart, labelled with
their folder names.

Writes ``DIR/compare.md``: per entry, the epochs every seed finished, the logged env steps, each
metric (mean ± s.e. over seeds, ddof 0) at the **last epoch all entries finished** (the fair comparison:
same number of epochs), at the entry's own last epoch and its best epoch, and the median wall time
of an epoch; then per metric, its value at fixed logged env-step counts (``--at-steps``; default
four, up to the fewest final steps of any entry), a seed's value at S being that of its last epoch
logged at <= S steps, and its area under the curve over env steps up to that common end, divided by
the span (the mean metric over the steps), and every pair of entries' AUC difference with its standard
error. The PDAM terms are added when every run logged them,
and the exploration baseline (the paper's "Exploration" line of Figure 3: the mean episode return
of the ν rows each seed used, ``config.json``'s ``exploration.mean_episode_return``) of every entry
that records one for each of its seeds. ``DIR/compare.png`` has a panel per metric, a line per
entry, and the baseline as a dashed line on the ``eval_return`` panel.
"""
from __future__ import annotations

import json
import os
import sys
from collections import Counter
from typing import Mapping, NamedTuple, Sequence

import numpy as np

from lazyrl.run import metrics_log as lzlog
from lazyrl.run import plotting, rundir
from lazyrl.run.cli import ArgumentParser, int_at_least
from lazyrl.util.files import atomic_write_bytes

PDAM = plotting.PDAM_PANEL

# config.json entries that belong to one train.py process rather than to the experiment it runs:
# run folders equal in everything else hold seeds of one experiment and are merged. "seeds" are
# the process's seeds, "epochs" the length it was launched for (the tables use the epochs every
# seed finished), "lazyrl_version", "commit", "date", "command" and "host" say where and how it ran.
PER_PROCESS_KEYS = frozenset({"seeds", "epochs", "lazyrl_version", "commit", "date", "command", "host"})
# The same inside config.json's "exploration": the checksums and sources of the datasets this
# process's seeds used (a default dataset is rolled out per seed). Its env, count and per_seed stay
# part of the experiment, as does every field of "config".
PER_PROCESS_EXPLORATION_KEYS = frozenset({"checksum", "checksums", "source", "sources", "seeds",
                                          "mean_episode_return"})

DEFAULT_STEP_COUNT = 4  # fixed env-step counts of the steps table without --at-steps


class UsageError(Exception):
  pass


class RunFolder(NamedTuple):
  """One run folder as read: its path as given, its config.json and every row of its metrics.csv."""
  path: str
  meta: dict
  rows: list[dict]

  @property
  def seeds(self) -> list[int]:
    return sorted({r["seed"] for r in self.rows})


class Entry(NamedTuple):
  """A line of the tables: the folders of one experiment, and their rows of the epochs that every
  seed (of all those folders) finished."""
  label: str
  folders: tuple[RunFolder, ...]
  rows: list[dict]


class Curve(NamedTuple):
  """One seed's metric against its logged env steps, epoch by epoch."""
  steps: np.ndarray
  values: np.ndarray


def load_run(path: str) -> RunFolder:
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
  return RunFolder(path, meta, rows)


def experiment_key(meta: dict) -> str:
  """What the folders of one experiment share: config.json less the per-process entries."""
  kept = {k: v for k, v in meta.items() if k not in PER_PROCESS_KEYS}
  if isinstance(kept.get("exploration"), dict):
    kept["exploration"] = {k: v for k, v in kept["exploration"].items() if k not in PER_PROCESS_EXPLORATION_KEYS}
  return json.dumps(kept, sort_keys=True)


def algo_label(meta: dict) -> str:
  cfg = meta["config"]
  n = (meta.get("exploration") or {}).get("count")
  return cfg["algo"] + (f" ({n} expl.)" if n and cfg["env"] == "pointmaze" else "")


def finished_epochs(rows: Sequence[dict]) -> list[dict]:
  """The rows of the epochs that every seed of ``rows`` finished."""
  seeds = {r["seed"] for r in rows}
  full = {e for e in {r["epoch"] for r in rows} if {r["seed"] for r in rows if r["epoch"] == e} == seeds}
  return [r for r in rows if r["epoch"] in full]


def _folder_name(path: str) -> str:
  return os.path.basename(os.path.normpath(path))


def _distinct_labels(entries: list[Entry]) -> list[Entry]:
  """Entries of one label (one algorithm, different configs) get their folders' names appended,
  or their paths where the names clash too."""
  clash = Counter(e.label for e in entries)
  for name in (_folder_name, os.path.normpath):
    tagged = [e._replace(label=f"{e.label} [{'+'.join(name(f.path) for f in e.folders)}]")
              if clash[e.label] > 1 else e for e in entries]
    if len({e.label for e in tagged}) == len(tagged):
      break
  return tagged


def merge_runs(folders: Sequence[RunFolder]) -> list[Entry]:
  """One entry per experiment (:func:`experiment_key`), in the order given; its seeds are the
  union of its folders' and its rows those of the epochs all of them finished."""
  groups: dict[str, list[RunFolder]] = {}
  for folder in folders:
    groups.setdefault(experiment_key(folder.meta), []).append(folder)
  entries = []
  for group in groups.values():
    label = algo_label(group[0].meta)
    owner: dict[int, RunFolder] = {}
    for folder in group:
      for seed in folder.seeds:
        if seed in owner:
          raise UsageError(f"seed {seed} of {label} is in both {owner[seed].path} and {folder.path}")
        owner[seed] = folder
    rows = finished_epochs([r for folder in group for r in folder.rows])
    if not rows:
      raise UsageError(f"no epoch is finished by every seed of {', '.join(f.path for f in group)}")
    entries.append(Entry(label, tuple(group), rows))
  return _distinct_labels(entries)


def merged_note(entries: Sequence[Entry]) -> str:
  lines = [f"Merged into {e.label}: " + ", ".join(f"{f.path} (seeds {', '.join(map(str, f.seeds))})"
                                                  for f in e.folders) + "."
           for e in entries if len(e.folders) > 1]
  return "".join(f"\n{line}\n" for line in lines)


def exploration_returns(entry: Entry) -> list[float] | None:
  """The mean episode return of each seed's ν over the entry's folders (``config.json``'s
  ``exploration.mean_episode_return``), or None unless every folder records one for each seed."""
  values = []
  for folder in entry.folders:
    got = rundir.exploration_returns(folder.meta)
    if not got or any(v is None for v in got):
      return None
    values += [float(v) for v in got]
  return values


def baseline_note(entries: Sequence[Entry]) -> str:
  """The exploration baseline (the paper's "Exploration" line of Figure 3) of each entry that has one."""
  cells = [f"{e.label} {_mean_se_cell(v)} ({len(v)} seeds)" for e in entries
           if (v := exploration_returns(e)) is not None]
  if not cells:
    return ""
  return ("\nExploration baseline (the dashed line of compare.png): the mean episode return of the ν "
          "rows each seed used, mean ± s.e. over seeds: " + "; ".join(cells) + ".\n")


def _table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
  lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
  return "\n".join(lines + ["| " + " | ".join(cells) + " |" for cells in rows]) + "\n"


def _at(rows: list[dict], epoch: int, metric: str) -> tuple[float, float] | None:
  vals = [r[metric] for r in rows if r["epoch"] == epoch and metric in r]
  return lzlog.mean_se(vals) if vals else None


def _ms(x: tuple[float, float] | None) -> str:
  return "—" if x is None else f"{x[0]:.4g} ± {x[1]:.2g}"


def _median_wall(rows: Sequence[dict]) -> str:
  vals = [r["wall_s"] for r in rows if "wall_s" in r]
  return f"{np.median(vals):.3g}" if vals else "—"


def summary(runs: Mapping[str, list[dict]], metrics: Sequence[str], best: bool = True,
            wall_time: bool = False) -> str:
  common = min(max(r["epoch"] for r in rows) for rows in runs.values())
  head = ["run", "seeds", "epochs done", "env steps (logged)"]
  for m in metrics:
    head += [f"{m} @ epoch {common} (common)", f"{m} @ own last"] + ([f"best epoch mean {m}"] if best else [])
  head += ["median epoch wall time (s)"] if wall_time else []
  table = []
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
    cells += [_median_wall(rows)] if wall_time else []
    table.append(cells)
  return _table(head, table) + f"\nEpochs are 0-based; 'common' is epoch {common}, the last one every run finished.\n"


def seed_curves(rows: Sequence[dict], metric: str) -> list[Curve]:
  curves = []
  for seed in sorted({r["seed"] for r in rows}):
    mine = sorted((r for r in rows if r["seed"] == seed and metric in r), key=lambda r: r["epoch"])
    curves.append(Curve(np.array([r["env_steps"] for r in mine], dtype=np.float64),
                        np.array([r[metric] for r in mine], dtype=np.float64)))
  return curves


def final_steps(rows: Sequence[dict]) -> float:
  """The logged env steps an entry reached: the most of any seed at its last epoch (a seed frozen
  after a NaN repeats its last good row, env steps included, and counts at its last good values)."""
  last = max(r["epoch"] for r in rows)
  return max(r["env_steps"] for r in rows if r["epoch"] == last)


def common_end(runs: Mapping[str, list[dict]]) -> float:
  """The fewest final logged env steps of any entry: where the areas under the curves stop."""
  return min(final_steps(rows) for rows in runs.values())


def value_at(curve: Curve, steps: float) -> float | None:
  """The metric of the policy after at most ``steps`` real steps: that of the seed's last epoch
  logged at <= ``steps`` (None if it has none)."""
  done = curve.values[curve.steps <= steps]
  return float(done[-1]) if len(done) else None


def mean_over_steps(curve: Curve, end: float) -> float | None:
  """The area under the curve (trapezoids over the logged env steps, from the seed's first epoch
  to ``end``, interpolated linearly at ``end``) divided by that span: the mean metric over the
  steps. None when the seed's first epoch is logged at ``end`` or later (no span)."""
  start = curve.steps[0]
  if start >= end:
    return None
  before = curve.steps < end
  x = np.append(curve.steps[before], end)
  y = np.append(curve.values[before], np.interp(end, curve.steps, curve.values))
  return float(np.trapezoid(y, x) / (end - start))


def default_steps(runs: Mapping[str, list[dict]], count: int = DEFAULT_STEP_COUNT) -> list[float]:
  """``count`` env-step counts ending at :func:`common_end`, evenly spaced by ``common_end / count``
  rounded to a multiple of the fewest steps any epoch logged (an epoch's worth, so that each count
  is where an epoch ends)."""
  end = common_end(runs)
  unit = min(r["env_steps"] for rows in runs.values() for r in rows)
  unit = unit if unit > 0 else 1.0
  spacing = max(1, round(end / count / unit)) * unit
  return [k * spacing for k in range(1, count) if k * spacing < end] + [end]


def _mean_se_cell(values: Sequence[float | None]) -> str:
  return "—" if not values or any(v is None for v in values) else _ms(lzlog.mean_se(values))


def seed_aucs(rows: list[dict], metric: str, end: float) -> list[float | None]:
  """Each seed's AUC of ``metric`` up to ``end`` (:func:`mean_over_steps`)."""
  return [mean_over_steps(c, end) for c in seed_curves(rows, metric)]


def steps_table(runs: Mapping[str, list[dict]], metric: str, at_steps: Sequence[float]) -> str:
  end = common_end(runs)
  head = ["run"] + [f"{metric} @ {s:.0f} steps" for s in at_steps] + [f"AUC: mean {metric} up to {end:.0f} steps"]
  table = []
  for label, rows in runs.items():
    curves = seed_curves(rows, metric)
    reached = final_steps(rows)
    cells = [label] + [_mean_se_cell([value_at(c, s) for c in curves]) if s <= reached else "—"
                       for s in at_steps]
    table.append(cells + [_mean_se_cell(seed_aucs(rows, metric, end))])
  note = (f"A cell is the mean ± s.e. (the standard deviation with ddof 0 over √seeds) over seeds of "
          f"each seed's {metric} at its last epoch logged at "
          f"≤ that many env steps (— where a seed has no such epoch or the run stopped short of it), and "
          f"the AUC per seed the trapezoid area under {metric} over logged env steps from its first epoch to "
          f"E = {end:.0f} (the fewest final steps of any run; interpolated linearly at E) divided by that "
          f"span, i.e. its mean {metric} over the steps.")
  return _table(head, table) + f"\n{note}\n"


def auc_differences(runs: Mapping[str, list[dict]], metric: str) -> str:
  """Every pair of entries' difference in mean AUC (:func:`mean_over_steps` up to
  :func:`common_end`), with the standard error of the difference, ``sqrt(se_a² + se_b²)`` (the
  seeds of two entries taken as independent samples), and the difference in those standard
  errors; "" with fewer than two entries or where a seed has no AUC."""
  end = common_end(runs)
  aucs = {label: seed_aucs(rows, metric, end) for label, rows in runs.items()}
  stats = {label: lzlog.mean_se(v) for label, v in aucs.items() if v and all(x is not None for x in v)}
  labels = [label for label in runs if label in stats]
  rows = []
  for i, a in enumerate(labels):
    for b in labels[i + 1:]:
      diff = stats[a][0] - stats[b][0]
      se = float(np.hypot(stats[a][1], stats[b][1]))
      rows.append([f"{a} − {b}", f"{diff:.4g}", f"{se:.2g}", f"{diff / se:.1f}" if se > 0 else "—"])
  if not rows:
    return ""
  head = ["pair", f"AUC difference ({metric})", "s.e. of the difference", "difference / s.e."]
  return (f"\n{metric}: the AUCs above, pair by pair (up to {end:.0f} steps):\n\n" + _table(head, rows)
          + "\nThe s.e. of a difference is sqrt(s.e.² + s.e.²) of the two AUCs (ddof 0, the seeds of two runs "
          "taken as independent samples).\n")


def main(argv=None) -> int:
  p = ArgumentParser(prog="compare_runs.py", description=__doc__.split("\n\n")[0])
  p.add_argument("runs", nargs="+", help="run folders (config.json + metrics.csv)")
  p.add_argument("--metric", action="append", help="metric to compare (default eval_return; repeatable)")
  p.add_argument("--at-steps", nargs="+", type=int_at_least("--at-steps", 1), metavar="N",
                 help="logged env-step counts of the steps table, increasing (default: "
                      f"{DEFAULT_STEP_COUNT} evenly spaced up to the fewest final steps of any run)")
  p.add_argument("--out", required=True, help="folder for compare.md and compare.png")
  p.add_argument("--title", default=None)
  args = p.parse_args(argv)
  if args.at_steps and any(b <= a for a, b in zip(args.at_steps, args.at_steps[1:])):
    p.error(f"--at-steps must be increasing, got {' '.join(map(str, args.at_steps))}")
  try:
    entries = merge_runs([load_run(path) for path in args.runs])
    envs = {e.folders[0].meta["config"]["env"] for e in entries}
    if len(envs) > 1:
      raise UsageError(f"runs of different envs ({', '.join(sorted(envs))}); compare one env at a time")
    metrics = args.metric or ["eval_return"]
    for m in metrics:
      missing = [e for e in entries if any(m not in r for r in e.rows)]
      if missing:
        columns = sorted(k for k in missing[0].rows[0] if k not in ("seed", "epoch"))
        raise UsageError(f"metric {m!r} is not in the metrics.csv of {', '.join(e.label for e in missing)}; "
                         f"valid choices: {', '.join(columns)}")
    if os.path.exists(args.out) and not os.path.isdir(args.out):
      raise UsageError(f"--out {args.out!r} is not a directory")
  except UsageError as e:
    print(f"compare_runs.py: error: {e}", file=sys.stderr)
    return 2
  os.makedirs(args.out, exist_ok=True)
  (env,) = envs
  title = args.title or env
  runs = {e.label: e.rows for e in entries}
  at_steps = args.at_steps or default_steps(runs)
  text = (f"# {title}: " + ", ".join(runs) + "\n\n" + summary(runs, metrics, wall_time=True) + merged_note(entries)
          + baseline_note(entries))
  for m in metrics:
    text += f"\n{m} at fixed logged env steps, and its area under the curve:\n\n" + steps_table(runs, m, at_steps)
    text += auc_differences(runs, m)
  with_pdam = all(all(k in r for k in PDAM for r in rows) for rows in runs.values())
  if with_pdam:
    text += "\nPDAM terms (paper Lemma 4.1, reward signs), same epochs:\n\n" + summary(runs, list(PDAM), best=False)
  atomic_write_bytes(os.path.join(args.out, "compare.md"), text.encode())
  baselines = {e.label: float(np.mean(v)) for e in entries if (v := exploration_returns(e)) is not None}
  plotting.plot_runs(os.path.join(args.out, "compare.png"), runs, metrics + (list(PDAM) if with_pdam else []), title,
                     baselines)
  print(text)
  print(f"wrote {os.path.join(args.out, 'compare.md')} and compare.png")
  return 0


if __name__ == "__main__":
  sys.exit(main())
