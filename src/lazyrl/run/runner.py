"""Training multi-seed runs: one compiled epoch for all seeds, the run's files after each epoch, resume.

:meth:`Run.new` starts a run of a :class:`lazyrl.config.Config` over its seeds in a run folder
(:mod:`lazyrl.run.rundir`), :meth:`Run.resume` continues one from its latest complete checkpoint;
:func:`train_interleaved` steps runs in turn to a run length, as one
:class:`lazyrl.run.options.RunOptions` says. :func:`lazyrl.run.launch.train` makes the runs of a
command's inputs and trains them (``scripts/train.py``). A seed whose epoch turns NaN / inf is
frozen at its last good state while the others train on (:mod:`lazyrl.run.faults`).
"""
from __future__ import annotations

import functools
import os
import sys
import time
from typing import Protocol, Sequence, runtime_checkable

import jax
import jax.numpy as jnp
import numpy as np

from lazyrl.run import checkpoint
from lazyrl.run import metrics_log as runlog
from lazyrl.run import plotting
from lazyrl.run import sharding
from lazyrl.run import tensorboard as tblog
from lazyrl.run.bar import Bar
from lazyrl.run.faults import NumericalFault, SeedFaults, check_finite, fault_masks
from lazyrl.run.options import RunOptions
from lazyrl.run.rundir import CHECKPOINTS, CURVE_FILE, METRICS_FILE, RunDir, exploration_baseline, run_record
from lazyrl.run.programs import (compile_epoch, compile_epoch_soon, init_on, init_seeds, make_epoch, put_seed,
                                 seed_keys, state_shapes)
# kept importable from here, where the benchmarks and older programs look for them
from lazyrl.run.programs import epoch_seeds, make_init  # noqa: F401
from lazyrl.run.rundir import RUN_FILE, read_run  # noqa: F401
from lazyrl.config import Config, config_from_dict
from lazyrl.datasets.format import Exploration
from lazyrl.errors import CheckpointError, LazyRLError

TB_STEP = "real_env_steps"  # the x axis of the TensorBoard events


@runtime_checkable
class Trainable(Protocol):
  """What :func:`train_interleaved` uses of a run: a :class:`Run`, or a stand-in in the tests."""

  config: Config  # its algo and epoch_length (the progress bar)
  title: str
  epoch: int      # the next epoch to train
  faults: SeedFaults

  def precompile(self) -> float: ...

  def step(self, epochs: int) -> dict[str, np.ndarray]: ...

  def close(self) -> None: ...


class Run:
  """One run folder being trained: its config, seeds, states, rows and next epoch.

  :meth:`new` and :meth:`resume` make one ready to step; it holds its folder's lock
  (:class:`lazyrl.run.rundir.RunDir`) until :meth:`close`. :meth:`step` trains one epoch and
  writes ``metrics.csv``, ``curve.png``, the TensorBoard events (``options.tensorboard``) and,
  every ``options.checkpoint_every`` epochs, a checkpoint. With ``options.stop_on_nonfinite`` a NaN / inf raises :class:`NumericalFault` at once; otherwise the
  faulty seeds are frozen (:meth:`step`).
  """

  def __init__(self, config: Config, seeds: Sequence[int], exploration: Exploration | None, folder: RunDir,
               record: dict, states, options: RunOptions = RunOptions(), epoch: int = 0,
               rows: Sequence[dict] = (), faults: Sequence[str] = (), compiling=None):
    """The run of the locked ``folder`` (its ``record``) at ``epoch``, with ``states`` and the
    ``rows`` and fault messages of the epochs before, and ``compiling`` the future of its epoch's
    compile (:func:`lazyrl.run.programs.compile_epoch_soon`) if one was started; :meth:`new` and
    :meth:`resume` make them."""
    self.config, self.seeds, self.exploration = config, list(seeds), exploration
    self.folder, self.record, self.options = folder, record, options
    self.out_dir = folder.path
    self.mesh = sharding.seed_mesh(options.devices, len(self.seeds))
    self.states = sharding.shard_seeds(states, self.mesh)
    self.epoch = int(epoch)
    self.rows = [dict(r, frozen=r.get("frozen", 0.0)) for r in rows]
    self.faults = SeedFaults(self.seeds, faults)
    for i, seed in enumerate(self.seeds):  # a seed frozen by an earlier process stays frozen
      mine = [r for r in self.rows if r["seed"] == seed]
      if mine and mine[-1]["frozen"]:
        self.faults.freeze(i, jax.tree.map(lambda x: checkpoint.to_host(x[i]), self.states), dict(mine[-1]))
    self.epoch_fn, self.compiling = make_epoch(config, self.mesh), compiling
    self.title = f"{config.algo} on {config.env}"
    self.tb = None  # opened by the first epoch's files (_write)

  @classmethod
  def new(cls, config: Config, seeds: Sequence[int], exploration: Exploration | None, out_dir: str,
          epochs: int | None = None, options: RunOptions = RunOptions()) -> Run:
    """A new run of ``config`` over ``seeds`` in ``out_dir``, to train to ``epochs`` (default
    ``config.num_epochs``; recorded in ``config.json``). A folder that holds another run is refused
    unless ``options.overwrite``; ν is the first ``config.nu_size`` rows of ``exploration``."""
    record = run_record(config, seeds, exploration, epochs)  # checks the datasets against the seeds
    mesh = sharding.seed_mesh(options.devices, len(seeds))  # checks the device count
    folder = RunDir.create(out_dir, record, options.overwrite)
    with folder.closed_on_error():
      like = sharding.abstract_on(state_shapes(config, seeds, exploration), mesh)
      compiling = compile_epoch_soon(config, like, mesh)  # beside the init's compile and run
      return cls(config, seeds, exploration, folder, record, init_on(mesh, config, seeds, exploration), options,
                 compiling=compiling)

  @classmethod
  def resume(cls, config: Config, seeds: Sequence[int], exploration: Exploration | None, out_dir: str,
             epochs: int | None = None, options: RunOptions = RunOptions()) -> Run:
    """The run in ``out_dir`` at its latest complete checkpoint (at its start before the first), to
    train to ``epochs`` (default: the run length it was started with). ``config`` and ``seeds``
    must be the recorded ones; it gives the metrics of an uninterrupted run."""
    record = run_record(config, seeds, exploration, epochs)
    mesh = sharding.seed_mesh(options.devices, len(seeds))
    folder, old = RunDir.open(out_dir)
    with folder.closed_on_error():
      # compared as configs: a run recorded before a field was added has that field's default
      if old["config_obj"].to_dict() != record["config"] or old["seeds"] != record["seeds"]:
        raise CheckpointError(f"{out_dir!r} holds a run of another config or other seeds")
      if epochs is None:
        record["epochs"] = int(old.get("epochs", config.num_epochs))
      like = sharding.abstract_on(state_shapes(config, seeds, exploration), mesh)  # checks the dataset first
      compiling = compile_epoch_soon(config, like, mesh)  # beside the init or the restore
      if checkpoint.latest_epoch(folder.checkpoints) is None:
        return cls(config, seeds, exploration, folder, record, init_on(mesh, config, seeds, exploration), options,
                   compiling=compiling)
      states, meta = checkpoint.restore(folder.checkpoints, like, expect={"seeds": record["seeds"]})
      saved = config_from_dict(meta["config"]).to_dict() if "config" in meta else record["config"]
      if saved != record["config"]:
        fields = ", ".join(sorted(k for k in set(saved) | set(record["config"])
                                  if saved.get(k) != record["config"].get(k)))
        raise CheckpointError(f"checkpoint {meta.get('epoch')} in {folder.checkpoints} belongs to another run: "
                              f"its config differs ({fields})")
      return cls(config, seeds, exploration, folder, record, states, options, epoch=meta["epoch"],
                 rows=meta["rows"], faults=meta.get("faults", []), compiling=compiling)

  @functools.cached_property
  def like(self):
    """The shapes and dtypes of the run's state (:func:`state_shapes`)."""
    return state_shapes(self.config, self.seeds, self.exploration)

  def _tb_rows(self, rows):
    """Rows with the x axis of TensorBoard: real env steps (``env_steps`` / the logging multiplier)."""
    mult = self.config.env_steps_multiplier
    return [dict(r, **{TB_STEP: int(round(r["env_steps"] / mult))}) for r in rows]

  def precompile(self) -> float:
    """Compiles the epoch ahead of time (or waits for the compile :meth:`new` or :meth:`resume`
    started) and uses it; the seconds the compile took."""
    if self.compiling is not None:
      (self.epoch_fn, seconds), self.compiling = self.compiling.result(), None
      return seconds
    t0 = time.perf_counter()
    self.epoch_fn = compile_epoch(self.config, self.states, self.mesh)
    return time.perf_counter() - t0

  def _last_good(self, index: int) -> dict:
    """The state a seed freezes at: its slice of the latest checkpoint (on the host), or its
    initial state before the first checkpoint."""
    if checkpoint.latest_epoch(self.folder.checkpoints) is not None:
      return checkpoint.restore_seed(self.folder.checkpoints, self.like, index)
    one = init_seeds(self.config, seed_keys(self.seeds[index:index + 1]),
                     None if self.exploration is None else self.exploration.seeds_slice(index, index + 1))
    return jax.tree.map(lambda x: checkpoint.to_host(x[0]), one)

  def _freeze(self, metrics: dict[str, np.ndarray], epoch: int) -> None:
    """Freezes the seeds whose epoch was not finite and are not frozen yet, each at its last good
    state and row (:meth:`lazyrl.run.faults.SeedFaults.new_faults`, which raises
    :class:`NumericalFault` before any file of the epoch is written when no seed is left)."""
    masks, rows = fault_masks(metrics), runlog.rows_from_metrics(metrics, self.seeds, epoch)
    for i in self.faults.new_faults(metrics, epoch):
      mine = [r for r in self.rows if r["seed"] == self.seeds[i]]
      row = dict(mine[-1] if mine else rows[i], frozen=1.0, nonfinite=float(masks[i]))
      self.faults.freeze(i, self._last_good(i), row)

  def step(self, epochs: int) -> dict[str, np.ndarray]:
    """Trains epoch ``self.epoch`` of every seed and writes the run's files (a checkpoint also
    after the last of ``epochs``); the epoch's metrics.

    A seed whose epoch reports NaN / inf (``nonfinite``, or a non-finite metric) is frozen: its
    state is put back to its last good checkpointed state (read on the host) after this and every
    later epoch, and its rows repeat its last good row with ``frozen`` = 1 and ``nonfinite`` its
    fault mask. With ``options.stop_on_nonfinite`` the fault raises :class:`NumericalFault`
    instead, before any file of the epoch is written.
    """
    epoch = self.epoch
    t0 = time.perf_counter()
    if self.compiling is not None:
      self.precompile()
    self.states, metrics = self.epoch_fn(self.states)
    metrics = jax.device_get(metrics)
    if self.options.stop_on_nonfinite:
      check_finite(metrics, self.seeds, epoch)
    else:
      self._freeze(metrics, epoch)
    frozen = self.faults.frozen
    for i, f in frozen.items():
      self.states = put_seed(self.states, jnp.int32(i), jax.tree.map(checkpoint.to_device, f["state"]))
    if frozen:
      self.states = sharding.shard_seeds(self.states, self.mesh)
    new_rows = [dict(r, frozen=0.0) for r in runlog.rows_from_metrics(metrics, self.seeds, epoch)]
    for i, f in frozen.items():
      new_rows[i] = dict(f["row"], epoch=epoch)
    for r in new_rows:
      r["wall_s"] = time.perf_counter() - t0
    self.rows.extend(new_rows)
    self._write(epoch, epochs, metrics, new_rows)
    self.epoch = epoch + 1
    return metrics

  def _write(self, epoch: int, epochs: int, metrics: dict[str, np.ndarray], new_rows: list[dict]) -> None:
    """The run's files after ``epoch``; the checkpoint first, so that a failed write changes no file
    (the TensorBoard folders included: the first epoch this process trains rewrites them)."""
    try:
      if (epoch + 1) % self.options.checkpoint_every == 0 or epoch + 1 == epochs:
        checkpoint.save(self.folder.checkpoints, epoch + 1, self.states,
                        {"rows": self.rows, "seeds": self.seeds, "config": self.record["config"],
                         "faults": self.faults.messages})
      self.folder.record_epochs(self.record["epochs"])
      runlog.write_csv(self.folder.file(METRICS_FILE), self.rows)
      panels = ("eval_return", "success_rate") if "success_rate" in metrics else ("eval_return",)
      if plotting.PDAM_PANEL[0] in metrics:
        panels += (plotting.PDAM_PANEL,)
      plotting.plot_curves(self.folder.file(CURVE_FILE), self.rows, self.title, panels,
                           baseline=exploration_baseline(self.record))
      if self.tb is not None:
        self.tb.write_rows(self._tb_rows(new_rows))
      elif self.options.tensorboard:  # each seed's folder written anew, with every row of the run
        self.tb = tblog.TensorBoardLog(self.out_dir, self.seeds, config=self.record["config"],
                                       kept_rows=self._tb_rows(self.rows), step_key=TB_STEP)
    except OSError as e:  # metrics.csv / curve.png (checkpoint writes raise CheckpointError)
      raise LazyRLError(f"could not write to {self.out_dir}: {e.strerror or e}") from None

  def close(self) -> None:
    """Closes the TensorBoard files and releases the folder (again: nothing)."""
    if self.tb is not None:
      self.tb.close()
      self.tb = None
    self.folder.close()


def train_interleaved(runs: Sequence[Trainable], epochs: int, options: RunOptions = RunOptions(),
                      precompile: bool = True) -> bool:
  """Trains several runs in one process, epoch by epoch in turn, until ``epochs``, and closes them.

  The runs stay in lockstep (a round steps every run at the lowest epoch), so a comparison stopped
  at any point has the same number of epochs for every run, and one process pays the imports and
  the datasets once (separate processes sharing a GPU are time-sliced). With ``precompile`` the
  epochs are compiled first, one after another (in threads, six compiles in two such processes
  took ~250 s on an H100 host, about their serial sum), with a line on stderr before and after.
  ``options.progress``: a bar of real env steps; ``options.budget_minutes`` stops before a round
  that would overrun it, judged by the previous round. True when every run reached ``epochs``; a
  run with frozen seeds raises :class:`NumericalFault` naming every fault once the others are done.
  """
  t_start = time.perf_counter()
  deadline = options.deadline(t_start)
  todo_runs = [r for r in runs if r.epoch < epochs]
  if precompile and todo_runs:
    print("lazyrl: compiling the epoch" + ("s" if len(todo_runs) > 1 else "") + "…", file=sys.stderr, flush=True)
    secs = [r.precompile() for r in todo_runs]
    print("lazyrl: compiled " + ", ".join(f"{r.title} ({s:.0f} s)" for r, s in zip(todo_runs, secs))
          + f" in {time.perf_counter() - t_start:.0f} s", file=sys.stderr, flush=True)
  bar = Bar(runs, epochs) if options.progress and runs else None
  last_round = None
  try:
    while todo := [r for r in runs if r.epoch < epochs]:
      low = min(r.epoch for r in todo)
      if deadline is not None and last_round is not None and time.perf_counter() + last_round > deadline:
        print(f"lazyrl: stopping at epoch {low} of {epochs}: another round ({last_round:.0f} s) would "
              f"overrun the {deadline - t_start:.0f} s budget", file=sys.stderr, flush=True)
        return False
      t0 = time.perf_counter()
      for run in (r for r in todo if r.epoch == low):
        if bar is not None:
          bar.start(run)
        try:
          metrics = run.step(epochs)
        except NumericalFault as e:
          if len(runs) == 1:
            raise
          raise NumericalFault(f"{run.title}: {e}") from None  # which of the runs
        if bar is not None:
          bar.done(run, metrics)
      last_round = time.perf_counter() - t0
  finally:
    if bar is not None:
      bar.close()
    for run in runs:
      run.close()
  faulty = [(r.title, r.faults.summary()) for r in runs if r.faults.messages]
  if faulty:
    fault = NumericalFault("; ".join((f"{title}: " if len(runs) > 1 else "") + text for title, text in faulty))
    fault.frozen = True
    raise fault
  return True


def final_state(config: Config, seeds: Sequence[int], exploration: Exploration | None, out_dir: str):
  """The latest checkpointed states of a run (for analysis and tests)."""
  return checkpoint.restore(os.path.join(out_dir, CHECKPOINTS), state_shapes(config, seeds, exploration))[0]
