#!/usr/bin/env python
"""The wall time of a whole paper-length run, estimated from a few timed epochs.

    python benchmarks/run_time.py --env hopper --algo lamps --seeds 5 --set mjx_solver=fast
    python benchmarks/run_time.py --env ant --seeds 1 --epochs-at 0 75 149

A run's epochs cost more as it goes: the model data D grows by ``1 + 1`` rows a real step (the
learner's and a ν sample; 1 for MBPO) until the ring is full, every fit's model epoch takes
``⌈0.8·|D| / 256⌉`` minibatches, and the rollouts lengthen with the schedule. This times the
compiled epoch (the runner's ``lamps_step_seeds``) on states set to the sizes epoch ``e`` has,
for each ``e`` of ``--epochs-at`` (default 0 50 100 149): D, the learner's real data, the rollout
buffer at the previous epoch's capacity, the epoch counter (so the rollout length) and the step
count. Their content is the initial state's (zeros where a real run holds data), which changes
no shape and no count but one: early stopping. So every fit is pinned to
``--model-epochs-per-fit`` model epochs (``num_epochs_train_model``, patience off; default 10, a
late fit of a 5-seed hopper LAMPS run), and the JSON records it. The estimate is

    run_min = (to_first_epoch_s + Σ_e epoch_s(e)) / 60,

``epoch_s`` interpolated linearly between the timed epochs, and ``to_first_epoch_s`` the time
from this process's start to the start of the first epoch (imports, dataset, init and compile;
cold unless a persistent compilation cache is set with ``--compile-cache``). The first timed
epoch runs twice (the second is kept; the first is the run's first epoch), the others once.

Writes ``results/run_time_<env>_<algo>_<N>seeds_<card>[_<tag>].json`` with ``run_min``,
``to_first_epoch_s``, ``epoch_s`` (by epoch), ``compile_s``, ``init_s``, the config, the
commit and the card.
"""
from __future__ import annotations

import time

PROCESS_START = time.time()

import argparse  # noqa: E402
import contextlib  # noqa: E402
import dataclasses  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


def process_start() -> float:
  """The process's start time (Linux: /proc/self/stat), else this module's import time."""
  try:
    with open("/proc/self/stat") as f:
      ticks = int(f.read().rsplit(")", 1)[1].split()[19])
    with open("/proc/stat") as f:
      boot = next(int(line.split()[1]) for line in f if line.startswith("btime"))
    return boot + ticks / os.sysconf("SC_CLK_TCK")
  except (OSError, ValueError, StopIteration, IndexError):
    return PROCESS_START


def rows_at(config, initial_rows: int, per_step: int, epoch: int, storage: int) -> int:
  """Rows a ring holds at the start of ``epoch``: the initial ones plus ``per_step`` a real step."""
  return min(storage, initial_rows + per_step * config.epoch_length * epoch)


def at_epoch(config, states, epoch: int):
  """The vmapped ``states`` with the clock and the ring sizes of the start of ``epoch``."""
  import jax.numpy as jnp

  def ring(r, size):
    storage = r.data["obs"].shape[1]
    size = min(size, storage)
    cap = r.capacity
    return r.replace(size=jnp.full_like(r.size, size), ptr=jnp.minimum(size, cap - 1) % cap)

  md, rd = states.model_data, states.real_data
  d_rows = rows_at(config, int(md.size[0]), 1 + int(config.uses_exploration), epoch, md.data["obs"].shape[1])
  r_rows = rows_at(config, int(rd.size[0]), 1, epoch, rd.data["obs"].shape[1])
  rollout_rows = 0 if epoch == 0 else config.rollout_buffer_capacity(config.rollout_length(epoch - 1))
  ro = states.rollouts.replace(capacity=jnp.full_like(states.rollouts.capacity, max(rollout_rows, 1)))
  return states.replace(
      model_data=ring(md, d_rows), real_data=ring(rd, r_rows),
      rollouts=ring(ro, rollout_rows) if epoch else states.rollouts,
      epoch=jnp.full_like(states.epoch, epoch),
      env_steps=jnp.full_like(states.env_steps, config.epoch_length * epoch))


def time_epochs(config, compiled, states, epochs_at: list[int]):
  """``[(times, metrics)]`` per epoch of ``epochs_at``: runs of the compiled epoch from the states
  of that epoch's start (each on a copy: the epoch donates its input), two for the first (its
  first run is the run's first epoch), one for the others."""
  import jax
  out = []
  for e in epochs_at:
    base = at_epoch(config, states, e)
    times = []
    for _ in range(1 if out else 2):
      st = jax.tree.map(lambda x: x.copy(), base)
      t0 = time.perf_counter()
      _, metrics = compiled(st)
      jax.block_until_ready(metrics)
      times.append(time.perf_counter() - t0)
    out.append((times, jax.device_get(metrics)))
  return out


def announce(sync_dir: str) -> None:
  """Counts this process in ``sync_dir`` (idempotent). A process that stops before it times, e.g.
  a lever that does not compile, is counted too (:func:`main`), so the others do not wait for it."""
  if sync_dir:
    os.makedirs(sync_dir, exist_ok=True)
    open(os.path.join(sync_dir, f"ready.{os.getpid()}"), "w").close()


@contextlib.contextmanager
def synced_timing(sync_dir: str, count: int, together: bool = False):
  """With ``sync_dir``: waits until ``count`` processes have reached this point (one file each),
  then holds an exclusive lock on ``sync_dir/lock`` (so no process compiles or times beside it),
  or, ``together``, times at once with the others (several processes sharing the card)."""
  if not sync_dir:
    yield
    return
  import fcntl
  announce(sync_dir)
  while len([f for f in os.listdir(sync_dir) if f.startswith("ready.")]) < count:
    time.sleep(0.05 if together else 1)
  if together:
    yield
    return
  with open(os.path.join(sync_dir, "lock"), "w") as lock:
    fcntl.flock(lock, fcntl.LOCK_EX)
    try:
      yield
    finally:
      fcntl.flock(lock, fcntl.LOCK_UN)


def lazyrl_file() -> str:
  """Where the timed library was imported from (a before/after pair runs two source trees)."""
  import lazyrl
  return os.path.relpath(lazyrl.__file__, os.path.dirname(HERE))


def estimate(epochs_at: list[int], epoch_s: list[float], num_epochs: int) -> float:
  """Σ over every epoch of ``epoch_s`` interpolated linearly between the timed ``epochs_at``."""
  import numpy as np
  return float(np.sum(np.interp(np.arange(num_epochs), epochs_at, epoch_s)))


def main(argv=None) -> int:
  start = process_start()
  from lazyrl.config import ALGOS
  from lazyrl.envs.registry import env_names

  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--env", required=True, choices=env_names())
  p.add_argument("--algo", default="lamps", choices=ALGOS)
  p.add_argument("--seeds", type=int, default=5, help="seeds vmapped in the run (default 5)")
  p.add_argument("--epochs-at", type=int, nargs="+", default=[0, 50, 100, 149],
                 help="epochs whose sizes are timed (default 0 50 100 149; clipped to the run)")
  p.add_argument("--model-epochs-per-fit", type=int, default=10,
                 help="model epochs every fit is pinned to (default 10)")
  p.add_argument("--exploration", default="random", help="'default', 'random' (default) or a path")
  p.add_argument("--compile-cache", default="off", metavar="DIR",
                 help="JAX's persistent compilation cache (default off: a cold start)")
  p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
  p.add_argument("--tag", default="")
  p.add_argument("--sync-dir", default="", metavar="DIR",
                 help="several processes sharing one card: after compiling, wait until --sync-count "
                      "processes have compiled (files in DIR), then time the epochs one process at a time")
  p.add_argument("--sync-count", type=int, default=1)
  p.add_argument("--sync-together", action="store_true",
                 help="with --sync-dir: the processes time their epochs at the same time (several runs "
                      "sharing one card, e.g. under CUDA MPS), not one after another")
  p.add_argument("--out", default=os.path.join(HERE, "results"))
  args = p.parse_args(argv)
  try:
    return run(args, start)
  finally:
    announce(args.sync_dir)


def run(args, start: float) -> int:
  import jax
  from common import commit, device_name, exploration_for, write_result
  import floor
  from lazyrl import config as cfg
  from lazyrl.errors import LazyRLError
  from lazyrl.run import runner
  from lazyrl.util.cache import enable_compilation_cache

  if args.seeds < 1 or args.model_epochs_per_fit < 1 or any(e < 0 for e in args.epochs_at):
    print("run_time.py: error: --seeds and --model-epochs-per-fit must be >= 1, --epochs-at >= 0",
          file=sys.stderr)
    return 2
  try:
    config = cfg.make_config(args.env, args.algo, **dict(cfg.parse_override(s) for s in args.set))
    exploration, source = exploration_for(config, args.exploration)
  except LazyRLError as e:
    print(f"run_time.py: error: {e}", file=sys.stderr)
    return 2
  if args.compile_cache != "off":
    enable_compilation_cache(args.compile_cache)
  epochs_at = sorted({min(e, config.num_epochs - 1) for e in args.epochs_at})
  pinned = dataclasses.replace(config, num_epochs_train_model=args.model_epochs_per_fit, patience=10 ** 9)

  t0 = time.perf_counter()
  states = runner.init_seeds(pinned, runner.seed_keys(range(args.seeds)), exploration)
  jax.block_until_ready(states)
  init_s = time.perf_counter() - t0
  t0 = time.perf_counter()
  compiled = runner.compile_epoch(pinned, states)
  compile_s = time.perf_counter() - t0
  to_first_epoch_s = time.time() - start
  epoch_s, first_s, counts = [], None, []
  with synced_timing(args.sync_dir, args.sync_count, args.sync_together):
    timed_from = time.time()
    timed = time_epochs(pinned, compiled, states, epochs_at)
    timed_until = time.time()
  for e, (times, metrics) in zip(epochs_at, timed):
    first_s = times[0] if first_s is None else first_s
    epoch_s.append(times[-1])
    counts.append(floor.epoch_counts(pinned, metrics))
    print(f"[run_time] seeds={args.seeds} epoch {e}: {times[-1]:.2f}s, "
          f"{counts[-1]['model_step']:.0f} model minibatches, {counts[-1]['sac_update']:.0f} SAC updates",
          file=sys.stderr, flush=True)
  total_s = to_first_epoch_s + estimate(epochs_at, epoch_s, config.num_epochs)
  dev = device_name()
  r = {"env": args.env, "algo": args.algo, "seeds": args.seeds, "run_min": total_s / 60,
       "to_first_epoch_s": to_first_epoch_s, "init_s": init_s, "compile_s": compile_s,
       "epochs_at": epochs_at, "epoch_s": dict(zip(map(str, epochs_at), epoch_s)),
       "first_epoch_run_s": first_s,
       "timed_span": [timed_from, timed_until], "timed_together": args.sync_together, "epoch_counts": dict(zip(map(str, epochs_at), counts)),
       "num_epochs": config.num_epochs, "model_epochs_per_fit": args.model_epochs_per_fit,
       "compile_cache": args.compile_cache, "exploration": source, "overrides": args.set,
       "config": config.to_dict(), "card": floor.device_slug(dev), "device": dev,
       "jax_version": jax.__version__, "commit": commit(), "library": os.path.dirname(lazyrl_file()), "date": datetime.date.today().isoformat(),
       "xla_flags": os.environ.get("XLA_FLAGS", "")}
  name = (f"run_time_{args.env}_{args.algo}_{args.seeds}seeds_{floor.device_slug(dev)}"
          f"{('_' + args.tag) if args.tag else ''}.json")
  write_result(args.out, name, r)
  print(json.dumps({k: r[k] for k in ("env", "algo", "seeds", "run_min", "to_first_epoch_s", "compile_s",
                                      "epoch_s", "card", "commit")}))
  return 0


if __name__ == "__main__":
  sys.exit(main())
