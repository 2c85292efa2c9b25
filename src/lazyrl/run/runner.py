"""Driving a multi-seed run: one compiled epoch for all seeds, metrics, plots, checkpoints, resume.

:func:`train` and :class:`Run` train a :class:`lazyrl.config.Config` exactly as given.
:mod:`lazyrl.run.launch`, which ``scripts/train.py`` is a thin command line over, builds them from
a command's inputs (env, algorithms, seeds, overrides, dataset or a folder to resume) and sizes
``expert_size`` to the dataset. A run directory holds
``config.json`` (the config and the seeds), ``metrics.csv`` (one row per seed per epoch),
``curve.png`` (refreshed every epoch) and ``checkpoints/`` (orbax, see :mod:`lazyrl.run.checkpoint`).
"""
from __future__ import annotations

import functools
import json
import os
import sys
import time
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from lazyrl.run import checkpoint
from lazyrl.run import metrics_log as runlog
from lazyrl.run import plotting
from lazyrl.run import sharding
from lazyrl.util.files import atomic_write_bytes
from lazyrl.engine.mbrl import init, lamps_step_seeds
from lazyrl.engine.numerics import fault_names
from lazyrl.config import Config, config_from_dict
from lazyrl.datasets.format import Exploration
from lazyrl.version import __version__
from lazyrl.errors import CheckpointError, LazyRLError

RUN_FILE = "config.json"


class NumericalFault(RuntimeError):
  """A NaN or inf appeared in a run (the message names the seed, epoch and quantity)."""


def seed_keys(seeds: Sequence[int]) -> jax.Array:
  return jax.vmap(jax.random.key)(jnp.asarray(list(seeds), dtype=jnp.uint32))


# Module-level jitted functions: one compilation per (config, number of seeds) per process.
init_seeds = jax.jit(jax.vmap(init, in_axes=(None, 0, None)), static_argnums=0)
epoch_seeds = jax.jit(lamps_step_seeds, static_argnums=0, donate_argnums=1)  # vmap, one shared clock


def make_init(config: Config):
  """``init_states(keys, exploration)``: jitted init of all seeds (vmapped over keys)."""
  return functools.partial(init_seeds, config)


def make_epoch(config: Config, mesh=None):
  """``epoch(states) -> (states, metrics)``: one compiled epoch of every seed (state donated).

  With a ``mesh`` (:func:`lazyrl.run.sharding.seed_mesh`) every device runs the epoch of its seeds.
  """
  if mesh is not None:
    return functools.partial(sharding.epoch_on_mesh, config, mesh)
  return functools.partial(epoch_seeds, config)


def compile_epoch(config: Config, states, mesh=None):
  """The epoch of :func:`make_epoch` compiled ahead of time for ``states`` (``lower().compile()``)."""
  if mesh is None:
    return epoch_seeds.lower(config, states).compile()
  return sharding.epoch_on_mesh.lower(config, mesh, states).compile()


def _run_record(config: Config, seeds: Sequence[int], exploration: Exploration | None) -> dict:
  meta = exploration.metadata if exploration is not None else {}
  return {"config": config.to_dict(), "seeds": [int(s) for s in seeds], "lazyrl_version": __version__,
          "exploration": {"env": meta.get("env"), "checksum": meta.get("checksum"),
                          "count": meta.get("count"), "source": meta.get("source")}}


def read_run(out_dir: str) -> dict:
  path = os.path.join(out_dir, RUN_FILE)
  if not os.path.isdir(out_dir):
    raise LazyRLError(f"run directory {out_dir!r} does not exist")
  if not os.path.exists(path):
    raise LazyRLError(f"{out_dir!r} is not a lazyrl run directory (no {RUN_FILE})")
  try:
    with open(path) as f:
      record = json.load(f)
    record["config_obj"] = config_from_dict(record["config"])
  except (json.JSONDecodeError, KeyError, TypeError) as e:
    raise LazyRLError(f"{path} is damaged ({type(e).__name__})") from None
  return record


def run_dirs(path: str) -> list[str]:
  """``[path]`` for a run directory; for a folder of runs (``train.py --algo A B``), its runs."""
  if not os.path.isdir(path):
    raise LazyRLError(f"run directory {path!r} does not exist")
  if os.path.exists(os.path.join(path, RUN_FILE)):
    return [path]
  subs = sorted(os.path.join(path, d) for d in os.listdir(path)
                if os.path.isfile(os.path.join(path, d, RUN_FILE)))
  if not subs:
    raise LazyRLError(f"{path!r} is not a lazyrl run directory (no {RUN_FILE}) and holds no run folders")
  return subs


def prepare_dir(out_dir: str, record: dict, overwrite: bool) -> None:
  """Creates the run directory, refusing one that holds a different run unless ``overwrite``."""
  path = os.path.join(out_dir, RUN_FILE)
  if os.path.exists(path) and not overwrite:
    with open(path) as f:
      try:
        old = json.load(f)
      except json.JSONDecodeError:
        old = None
    same = old is not None and old.get("config") == record["config"] and old.get("seeds") == record["seeds"]
    hint = "use --resume to continue it" if same else "it holds a different run"
    raise LazyRLError(f"output directory {out_dir!r} already holds a run ({hint}); pass --overwrite to replace it")
  if os.path.isdir(out_dir) and overwrite:
    for name in (RUN_FILE, "metrics.csv", "curve.png"):
      if os.path.exists(os.path.join(out_dir, name)):
        os.unlink(os.path.join(out_dir, name))
    import shutil  # pylint: disable=import-outside-toplevel
    shutil.rmtree(os.path.join(out_dir, "checkpoints"), ignore_errors=True)
  os.makedirs(out_dir, exist_ok=True)
  atomic_write_bytes(path, json.dumps(record, indent=2, sort_keys=True).encode())


def check_finite(metrics: dict[str, np.ndarray], seeds: Sequence[int], epoch: int) -> None:
  """Raises :class:`NumericalFault` naming the first seed, the epoch and the quantities at fault.

  ``nonfinite`` is the bitmask of ``NONFINITE_QUANTITIES`` set inside the compiled epoch
  (:func:`lazyrl.engine.mbrl.fault_names`): the quantities found first are named first, then
  those that followed within the epoch and any other non-finite metric.
  """
  mask = np.nan_to_num(np.asarray(metrics["nonfinite"], np.float64), nan=1.0).astype(np.int64)
  bad = mask > 0
  for v in metrics.values():
    bad |= ~np.isfinite(np.asarray(v))
  if not bad.any():
    return
  i = int(np.argmax(bad))
  names, first = fault_names(mask[i]), fault_names(mask[i], first=True) or fault_names(mask[i])
  later = [q for q in names if q not in first]
  others = [k for k, v in sorted(metrics.items()) if not np.isfinite(np.asarray(v)[i])]
  what = ", ".join(first) if names else "metrics " + ", ".join(others)
  if later:
    what += f" (then also {', '.join(later)})"
  if names and others:
    what += f" (non-finite metrics: {', '.join(others)})"
  also = [int(seeds[j]) for j in np.flatnonzero(bad) if j != i]
  where = f"seed {seeds[i]}" + (f" (also seeds {', '.join(map(str, also))})" if also else "")
  raise NumericalFault(f"non-finite values (NaN/inf) in {where} at epoch {epoch}: {what}")


class Run:
  """One run directory being trained: its config, seeds, states, rows and next epoch.

  Made ready to step by the constructor (a fresh run directory and initial states, or, with
  ``resume=True``, the latest complete checkpoint of ``out_dir``); :meth:`step` trains one epoch
  and writes ``metrics.csv``, ``curve.png`` and, every ``checkpoint_every`` epochs, a checkpoint.
  """

  def __init__(self, config: Config, seeds: Sequence[int], exploration: Exploration | None, out_dir: str,
               resume: bool = False, overwrite: bool = False, devices: int | None = None):
    self.config, self.seeds, self.out_dir = config, list(seeds), out_dir
    self.record = _run_record(config, seeds, exploration)
    self.ckpt_dir = os.path.join(out_dir, "checkpoints")
    init_states = make_init(config)
    self.mesh = sharding.seed_mesh(devices, len(seeds))
    keys = sharding.shard_seeds(seed_keys(seeds), self.mesh)
    self.rows: list[dict] = []
    self.epoch = 0
    if resume:
      old = read_run(out_dir)
      if old["config"] != self.record["config"] or old["seeds"] != self.record["seeds"]:
        raise CheckpointError(f"{out_dir!r} holds a run of another config or other seeds")
      like = sharding.abstract_on(jax.eval_shape(init_states, keys, exploration), self.mesh)
      if checkpoint.latest_epoch(self.ckpt_dir) is None:
        states = init_states(keys, exploration)
      else:
        states, meta = checkpoint.restore(self.ckpt_dir, like,
                                          expect={"config": self.record["config"], "seeds": self.record["seeds"]})
        self.epoch = int(meta["epoch"])
        self.rows = meta["rows"]
    else:
      prepare_dir(out_dir, self.record, overwrite)
      states = init_states(keys, exploration)
    self.states = sharding.shard_seeds(states, self.mesh)
    self.epoch_fn = make_epoch(config, self.mesh)
    self.title = f"{config.algo} on {config.env}"

  def precompile(self) -> float:
    """Compiles the epoch ahead of time and uses it; the seconds it took."""
    t0 = time.perf_counter()
    self.epoch_fn = compile_epoch(self.config, self.states, self.mesh)
    return time.perf_counter() - t0

  def step(self, epochs: int, checkpoint_every: int = 1) -> dict[str, np.ndarray]:
    """Trains epoch ``self.epoch`` of every seed and writes the run's files; the epoch's metrics."""
    epoch = self.epoch
    t0 = time.perf_counter()
    self.states, metrics = self.epoch_fn(self.states)
    metrics = jax.device_get(metrics)
    check_finite(metrics, self.seeds, epoch)
    new_rows = runlog.rows_from_metrics(metrics, self.seeds, epoch)
    for r in new_rows:
      r["wall_s"] = time.perf_counter() - t0
    self.rows.extend(new_rows)
    try:
      if (epoch + 1) % checkpoint_every == 0 or epoch + 1 == epochs:  # first: a failed write changes no file
        checkpoint.save(self.ckpt_dir, epoch + 1, self.states,
                        {"rows": self.rows, "seeds": self.seeds, "config": self.record["config"]})
      runlog.write_csv(os.path.join(self.out_dir, "metrics.csv"), self.rows)
      panels = ("eval_return", "success_rate") if "success_rate" in metrics else ("eval_return",)
      if plotting.PDAM_PANEL[0] in metrics:
        panels += (plotting.PDAM_PANEL,)
      plotting.plot_curves(os.path.join(self.out_dir, "curve.png"), self.rows, self.title, panels)
    except OSError as e:  # metrics.csv / curve.png (checkpoint writes raise CheckpointError)
      raise LazyRLError(f"could not write to {self.out_dir}: {e.strerror or e}") from None
    self.epoch = epoch + 1
    return metrics


def train(config: Config, seeds: Sequence[int], exploration: Exploration | None, out_dir: str,
          epochs: int | None = None, resume: bool = False, overwrite: bool = False,
          progress: bool = True, checkpoint_every: int = 1, devices: int | None = None,
          budget_s: float | None = None) -> list[dict]:
  """Trains ``config`` for every seed in one program; returns the metrics rows.

  ν is the first ``config.nu_size`` rows of ``exploration``: the config is used as given. To use a
  larger dataset whole, as ``scripts/train.py`` does unless ``expert_size`` is set, pass
  ``lazyrl.run.launch.expert_size_from_dataset(config, exploration)`` (or train through
  :mod:`lazyrl.run.launch`). With ``resume=True`` the run in ``out_dir`` continues from its latest complete checkpoint and
  gives the same metrics as an uninterrupted run. ``devices`` (default: all local devices, which
  must divide the number of seeds) spreads the seeds over a 1-D mesh (:mod:`lazyrl.run.sharding`).
  ``budget_s``: see :func:`train_interleaved`.
  """
  epochs = config.num_epochs if epochs is None else epochs
  run = Run(config, seeds, exploration, out_dir, resume=resume, overwrite=overwrite, devices=devices)
  train_interleaved([run], epochs, progress=progress, checkpoint_every=checkpoint_every,
                    budget_s=budget_s, precompile=False)
  return run.rows


def train_interleaved(runs: Sequence[Run], epochs: int, progress: bool = True, checkpoint_every: int = 1,
                      budget_s: float | None = None, precompile: bool = True) -> bool:
  """Trains several runs in one process, epoch by epoch in turn (round robin), until ``epochs``.

  The runs stay in lockstep (a round steps every run at the lowest epoch), so a comparison stopped
  at any point has the same number of epochs for every run, and one process pays the imports
  and the datasets once, where separate processes sharing a GPU are time-sliced. With
  ``precompile`` the epochs are compiled first, one after another (compiling them in threads was
  tried: on an H100 host six compiles in two such processes took ~250 s, about their serial sum).
  ``budget_s`` (seconds from the call) stops before a round that would overrun it, judged by the
  previous round's wall time. Returns True when every run reached ``epochs``.
  """
  t_start = time.perf_counter()
  if precompile and runs:
    secs = [r.precompile() for r in runs]
    print("lazyrl: compiled " + ", ".join(f"{r.title} ({s:.0f} s)" for r, s in zip(runs, secs))
          + f" in {time.perf_counter() - t_start:.0f} s", file=sys.stderr, flush=True)
  bar = None
  if progress:
    from tqdm.auto import tqdm  # pylint: disable=import-outside-toplevel
    total = sum(max(epochs, r.epoch) for r in runs)
    bar = tqdm(total=total, initial=sum(r.epoch for r in runs), unit="epoch", file=sys.stderr,
               dynamic_ncols=True, desc=runs[0].title if len(runs) == 1 else f"{len(runs)} runs")
  last_round = None
  try:
    while True:
      todo = [r for r in runs if r.epoch < epochs]
      if not todo:
        return True
      low = min(r.epoch for r in todo)
      if budget_s is not None and last_round is not None and \
          time.perf_counter() - t_start + last_round > budget_s:
        print(f"lazyrl: stopping at epoch {low} of {epochs}: another round ({last_round:.0f} s) would "
              f"overrun the {budget_s:.0f} s budget", file=sys.stderr, flush=True)
        return False
      t0 = time.perf_counter()
      for run in todo:
        if run.epoch != low:
          continue
        try:
          metrics = run.step(epochs, checkpoint_every)
        except NumericalFault as e:
          if len(runs) == 1:
            raise
          raise NumericalFault(f"{run.title}: {e}") from None  # which of the runs
        if bar is not None:
          post = runlog.progress_text(metrics)
          bar.set_postfix(post if len(runs) == 1 else {"run": run.config.algo, **post})
          bar.update(1)
      last_round = time.perf_counter() - t0
  finally:
    if bar is not None:
      bar.close()


def final_state(config: Config, seeds: Sequence[int], exploration: Exploration | None, out_dir: str):
  """The latest checkpointed states of a run (for analysis and tests)."""
  like = jax.eval_shape(make_init(config), seed_keys(seeds), exploration)
  return checkpoint.restore(os.path.join(out_dir, "checkpoints"), like)[0]


def default_out_dir(*configs: Config) -> str:
  """``runs/ENV-ALGO[-ALGO...]-TIME``: a run's directory, or the parent of interleaved runs."""
  algos = "-".join(c.algo for c in configs)
  return os.path.join("runs", f"{configs[0].env}-{algos}-{time.strftime('%Y%m%d-%H%M%S')}")
