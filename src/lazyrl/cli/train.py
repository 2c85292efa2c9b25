"""Train LAMPS (or a baseline) on one env, all seeds in one compiled program.

    python scripts/train.py --env ant --seeds 5
    python scripts/train.py --env hopper --algo mbpo-sysid --seeds 3 --epochs 20 --out runs/h
    python scripts/train.py --resume runs/h
    python scripts/train.py --env halfcheetah --set sac_hidden_size=256 --set patience=3
    python scripts/train.py --env hopper --algo lamps lamps-mm mbpo-sysid --budget-minutes 50 --out runs/cmp

Writes ``config.json``, ``metrics.csv`` (a row per seed per epoch), ``curve.png`` and orbax
checkpoints into ``--out``. Several ``--algo`` values train in one process, epochs in turn
(``lazyrl.run.runner.train_interleaved``: same epochs for every run, imports and dataset paid once),
each into ``--out/ENV-ALGO``; ``--resume`` of that parent folder continues them all. The runs, their
dataset (a shipped default rolled out per seed, ``--shared-exploration``: one for all; a larger one
than the preset's ν is used whole) and the training are
``lazyrl.run.launch``'s: a program calling it gets the same runs from the same inputs.
``--budget-minutes`` stops before an epoch (a round) that would overrun it. TensorBoard events go
to ``--out/tb/seed-<k>/`` (``--no-tensorboard``: none); the progress bar counts real env steps,
paced within an epoch by the one before (``--no-progress``: no bar). ``--resume DIR`` trains to the epoch count the
run was started with (``--epochs N`` changes it). A seed whose epoch turns NaN / inf is frozen at
its last good state while the others train on; the run then ends with exit code 3 naming it
(``--stop-on-nonfinite``: stop the whole run at once). Bad flags: one line on stderr, exit code 2.
A run folder is written by one process at a time: a second one on it (also ``--resume`` of a run
still training) is one line on stderr, exit code 2.

The run flags (progress, TensorBoard, checkpoints, budget, devices, compile cache, overwrite,
NaN / inf) are the fields of ``lazyrl.run.options.RunOptions``, by name (:func:`run_options`).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

from lazyrl.run.options import RunOptions


def build_parser():
  from lazyrl.run.cli import ArgumentParser, int_at_least, positive_float
  from lazyrl.config import ALGOS
  from lazyrl.envs.registry import BACKENDS, env_names
  p = ArgumentParser(prog="train.py", description=__doc__.split("\n\n")[0],
                     formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--env", choices=env_names(), help="environment")
  p.add_argument("--algo", choices=ALGOS, nargs="+", default=["lamps"],
                 help="algorithm (default: lamps); several train interleaved in one process")
  p.add_argument("--seeds", type=int_at_least("--seeds", 1), default=5, help="number of seeds (default 5)")
  p.add_argument("--seed", type=int_at_least("--seed", 0), default=0, help="first seed; seeds are SEED..SEED+N-1")
  p.add_argument("--devices", type=int_at_least("--devices", 1),
                 help="devices to spread the seeds over (default: all local ones); must divide the seeds")
  p.add_argument("--epochs", type=int_at_least("--epochs", 1),
                 help="epochs to train (default: the paper's run length; on --resume, the run's own)")
  p.add_argument("--exploration", help="exploration dataset file (shared by every seed), or ENV[:SAMPLES] for "
                                       "a shipped default (one per seed: seed s rolls out with seed s)")
  p.add_argument("--shared-exploration", action="store_true",
                 help="one default dataset (rolled out with seed 0) for every seed instead of one per seed")
  p.add_argument("--out", help="run directory (default runs/ENV-ALGO-TIME)")
  p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its latest checkpoint")
  p.add_argument("--backend", choices=BACKENDS, help="Brax physics backend (default mjx)")
  p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config field")
  p.add_argument("--overwrite", action="store_true", help="replace a different run in --out")
  p.add_argument("--checkpoint-every", type=int_at_least("--checkpoint-every", 1), default=1,
                 help="checkpoint every N epochs (default 1)")
  p.add_argument("--budget-minutes", type=positive_float("--budget-minutes"),
                 help="stop before an epoch (a round of every run) that would end more than this many "
                      "minutes after train.py started, judged by the previous one")
  p.add_argument("--no-progress", dest="progress", action="store_false",
                 help="no progress bar")
  p.add_argument("--no-tensorboard", dest="tensorboard", action="store_false",
                 help="write no TensorBoard events (tb/)")
  p.add_argument("--stop-on-nonfinite", action="store_true",
                 help="stop the whole run at the first NaN / inf (default: freeze only that seed)")
  p.add_argument("--compile-cache", metavar="DIR",
                 help="JAX's persistent compilation cache (default $LAZYRL_COMPILE_CACHE or "
                      "~/.cache/lazyrl/jax-compile; 'off' disables): a rerun of a config skips its compile")
  return p


def run_options(args: argparse.Namespace, started: float | None = None) -> RunOptions:
  """The :class:`RunOptions` of the parsed flags: each field from the flag of its name, the budget
  counted from ``started``."""
  return RunOptions(started=started, **{f.name: getattr(args, f.name) for f in dataclasses.fields(RunOptions)
                                        if f.name != "started"})


def main(argv=None) -> int:
  t_start = time.perf_counter()
  parser = build_parser()
  args = parser.parse_args(argv)
  from lazyrl import config as cfg
  from lazyrl.run import launch, sharding
  from lazyrl.run.faults import NumericalFault
  from lazyrl.errors import LazyRLError

  out = args.resume or args.out
  try:
    options = run_options(args, started=t_start)  # the budget counts from here
    launch.enable_cache(options)
    if args.resume:
      if args.shared_exploration:
        parser.error("--shared-exploration applies to new runs; a resumed run keeps the datasets it started with")
      plan = launch.resume_runs(args.resume, env=args.env)
    else:
      if not args.env:
        parser.error("--env is required (or --resume DIR)")
      overrides = dict(cfg.parse_override(s) for s in args.set)
      if args.backend:
        overrides["backend"] = args.backend
      plan = launch.new_runs(args.env, args.algo, range(args.seed, args.seed + args.seeds), overrides,
                             out=args.out, shared_exploration=args.shared_exploration)
    out, seeds = plan.out, plan.seeds
    devices = sharding.device_count(options.devices, len(seeds))
    note = launch.cpu_note(plan)
    if note and not args.exploration:  # before building a shipped dataset (a minute on a CPU)
      print(note, file=sys.stderr)
    plan, exploration = launch.load_dataset(plan, args.exploration)
    if note and args.exploration:  # after a file was checked: a bad one gives its one line alone
      print(note, file=sys.stderr)
    epochs = args.epochs or plan.epochs
    print(f"lazyrl: {', '.join(c.algo for c in plan.configs)} on {plan.env} ({plan.configs[0].backend}), "
          f"seeds {seeds[0]}..{seeds[-1]}, {epochs} epochs on {devices} device{'s' if devices > 1 else ''} "
          f"-> {out}", file=sys.stderr)
    launch.train(plan, exploration, args.epochs, options)
  except LazyRLError as e:
    print(f"train.py: error: {e}", file=sys.stderr)
    return 2
  except NumericalFault as e:
    kept = "their last good state is in the checkpoints" if e.frozen else "the last good checkpoint is kept"
    print(f"train.py: error: {e}; {kept} in {out}", file=sys.stderr)
    return 3
  except KeyboardInterrupt:
    print("train.py: interrupted; resume with --resume", file=sys.stderr)
    return 130
  if len(plan.configs) == 1:
    print(f"done: {os.path.join(out, 'metrics.csv')}", file=sys.stderr)
  else:
    print(f"done: {out}/*/metrics.csv; compare: python scripts/compare_runs.py {out}/* --out {out}",
          file=sys.stderr)
  return 0


if __name__ == "__main__":
  sys.exit(main())
