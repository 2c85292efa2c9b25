#!/usr/bin/env python
"""Seeds against time: a table and a plot from the JSONs of ``iteration_time.py``.

    python benchmarks/seeds_scaling.py --env ant --device h100
    python benchmarks/seeds_scaling.py --env ant --device h100 --tag seeds --out benchmarks/results

Reads ``results/iteration_<env>_<algo>_<N>seeds_<device>[_<tag>].json`` for every N found, and
writes ``seeds_<env>_<algo>_<device>[_<tag>].md`` (the table: epoch time, its ratio to one seed,
floor, epoch/floor, compile time, peak memory, whether it ran out of memory) and the same name
``.png`` (epoch time and peak memory against seeds, with a 1.5x-of-one-seed reference line). Only
JSONs of one commit are put side by side (the newest commit among them, unless ``--commit``), so a
ratio always compares numbers of the same code; a seed count measured only at another commit is
left out and named.
"""
from __future__ import annotations

import glob
import json
import os
import re
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
REFERENCE_RATIO = 1.5  # reference line: 5 seeds at 1.5x the wall time of 1 seed


def load(results: str, env: str, algo: str, device: str, tag: str) -> list[dict]:
  """The JSONs of one (env, algo, device, tag), one per seed count, sorted by seeds."""
  suffix = f"_{tag}" if tag else ""
  pat = re.compile(rf"iteration_{re.escape(env)}_{re.escape(algo)}_(\d+)seeds_{re.escape(device)}{re.escape(suffix)}\.json$")
  rows = []
  for path in glob.glob(os.path.join(results, "iteration_*.json")):
    if pat.search(os.path.basename(path)):
      with open(path) as f:
        try:
          r = json.load(f)
        except json.JSONDecodeError as e:
          raise ValueError(f"{path}: not valid JSON ({e})") from None
      if not isinstance(r, dict) or "seeds" not in r:
        raise ValueError(f"{path}: not an iteration_time.py result (no 'seeds')")
      r["_path"] = os.path.basename(path)
      rows.append(r)
  return sorted(rows, key=lambda r: r["seeds"])


def same_commit(rows: list[dict], commit: str | None) -> tuple[list[dict], list[dict]]:
  """(rows of the chosen commit, rows left out). The chosen one is ``commit`` or the newest date's."""
  if not rows:
    return [], []
  if commit is None:
    commit = max(rows, key=lambda r: (r.get("date", ""), r["seeds"])).get("commit")
  return [r for r in rows if r.get("commit") == commit], [r for r in rows if r.get("commit") != commit]


def _fmt(x, spec: str, none: str = "—") -> str:
  return none if x is None else format(x, spec)


def table(rows: list[dict]) -> str:
  """Markdown table of seed counts; ratios are to the 1-seed epoch of the same rows."""
  one = next((r["epoch_s"] for r in rows if r["seeds"] == 1 and r.get("epoch_s")), None)
  lines = ["| seeds | epoch (s) | epoch / 1-seed epoch | s per seed-epoch | floor (s) | epoch / floor | compile (s) | peak memory |",
           "| --- | --- | --- | --- | --- | --- | --- | --- |"]
  for r in rows:
    if r.get("out_of_memory"):
      lines.append(f"| {r['seeds']} | out of memory | — | — | — | — | — | > card |")
      continue
    e = r.get("epoch_s")
    ratio = None if (e is None or one is None) else e / one
    mem = r.get("peak_memory_bytes")
    lines.append(f"| {r['seeds']} | {_fmt(e, '.2f')} | {_fmt(ratio, '.2f')} | {_fmt(None if e is None else e / r['seeds'], '.2f')} "
                 f"| {'out of memory' if r.get('floor_out_of_memory') else _fmt(r.get('floor_s'), '.2f')} | {_fmt(r.get('epoch_over_floor'), '.2f')} | {_fmt(r.get('compile_s'), '.1f')} "
                 f"| {_fmt(None if mem is None else mem / 1e9, '.1f')} GB |".replace("— GB", "—"))
  return "\n".join(lines)


def plot(path: str, rows: list[dict], title: str) -> None:
  from lazyrl.run import plotting  # sets the Agg backend
  import matplotlib
  import matplotlib.ticker
  import matplotlib.pyplot as plt
  ok = [r for r in rows if r.get("epoch_s")]
  fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
  s = [r["seeds"] for r in ok]
  a.plot(s, [r["epoch_s"] for r in ok], "o-", label="epoch (median)")
  if any(r.get("floor_s") for r in ok):
    fl = [r for r in ok if r.get("floor_s")]
    a.plot([r["seeds"] for r in fl], [r["floor_s"] for r in fl], "s--", label="floor")
  one = next((r["epoch_s"] for r in ok if r["seeds"] == 1), None)
  if one:
    a.plot(s, [one * x for x in s], ":", color="grey", label="seeds × 1-seed epoch (separate runs)")
    a.axhline(REFERENCE_RATIO * one, color="red", lw=0.8, label="1.5 × 1-seed epoch")
  for r in rows:
    if r.get("out_of_memory"):
      a.axvline(r["seeds"], color="black", lw=0.8, ls="--")
      a.text(r["seeds"], a.get_ylim()[1] * 0.9, " out of memory", rotation=90, va="top", fontsize=8)
  a.set(xlabel="seeds (vmapped)", ylabel="seconds per epoch", xscale="log", title=title)
  a.set_xticks(s, [str(x) for x in s])
  a.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
  a.legend(fontsize=7)
  mem = [r for r in ok if r.get("peak_memory_bytes")]
  b.plot([r["seeds"] for r in mem], [r["peak_memory_bytes"] / 1e9 for r in mem], "o-")
  b.set(xlabel="seeds (vmapped)", ylabel="peak memory (GB)", title="peak memory")
  plotting.save_figure(fig, path)


def main(argv=None) -> int:
  from lazyrl.run.cli import ArgumentParser
  p = ArgumentParser(prog="seeds_scaling.py", description=__doc__.split("\n\n")[0])
  p.add_argument("--env", required=True)
  p.add_argument("--algo", default="lamps")
  p.add_argument("--device", required=True, help="device tag of the file names: cpu, h100, h200, ...")
  p.add_argument("--tag", default="", help="file-name suffix the iteration JSONs were written with")
  p.add_argument("--commit", help="use only JSONs of this commit (default: the newest one's)")
  p.add_argument("--results", default=os.path.join(HERE, "results"))
  p.add_argument("--out", default=None, help="where to write the table and plot (default: --results)")
  args = p.parse_args(argv)
  if not os.path.isdir(args.results):
    print(f"seeds_scaling.py: error: --results {args.results!r} is not a directory", file=sys.stderr)
    return 2
  try:
    rows = load(args.results, args.env, args.algo, args.device, args.tag)
  except ValueError as e:
    print(f"seeds_scaling.py: error: {e}", file=sys.stderr)
    return 2
  from lazyrl.util.files import atomic_write_bytes
  rows, left = same_commit(rows, args.commit)
  if not rows:
    print(f"seeds_scaling.py: error: no iteration_{args.env}_{args.algo}_*seeds_{args.device}"
          f"{'_' + args.tag if args.tag else ''}.json in {args.results}"
          f"{' at commit ' + args.commit if args.commit else ''}", file=sys.stderr)
    return 2
  r0 = rows[0]
  head = (f"{args.env}, {args.algo}, {r0.get('device')}, jax {r0.get('jax_version')}, commit {r0.get('commit')}, "
          f"{r0.get('date')}, overrides {r0.get('overrides') or 'none'}")
  text = f"Seeds against epoch time: {head}\n\n{table(rows)}\n"
  if left:
    text += "\nLeft out (other commits): " + ", ".join(f"{r['_path']} ({r.get('commit')})" for r in left) + "\n"
  out = args.out or args.results
  os.makedirs(out, exist_ok=True)
  base = os.path.join(out, f"seeds_{args.env}_{args.algo}_{args.device}{'_' + args.tag if args.tag else ''}")
  atomic_write_bytes(base + ".md", text.encode())
  plot(base + ".png", rows, f"{args.env} {args.algo}, {r0.get('device')}")
  print(text)
  print(f"wrote {base}.md and {base}.png")
  return 0


if __name__ == "__main__":
  sys.exit(main())
