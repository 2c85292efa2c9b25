"""Driving a multi-seed run: one compiled epoch for all seeds, metrics, plots, checkpoints, resume.

:func:`train` and :class:`Run` train a :class:`lazyrl.config.Config` exactly as given.
:mod:`lazyrl.run.launch`, which ``scripts/train.py`` is a thin command line over, builds them from
a command's inputs (env, algorithms, seeds, overrides, dataset or a folder to resume) and sizes
``expert_size`` to the dataset. A run directory holds
``config.json`` (the config, the seeds and the epochs the run trains to), ``metrics.csv`` (one row
per seed per epoch), ``curve.png`` (refreshed every epoch), ``tb/seed-<k>/`` (TensorBoard events,
:mod:`lazyrl.run.tensorboard`) and ``checkpoints/`` (orbax, see :mod:`lazyrl.run.checkpoint`).

A seed whose epoch reports NaN / inf (the ``nonfinite`` metric) is frozen at its last good
checkpointed state while the other seeds train on (``stop_on_nonfinite=False``, the default); the
run raises :class:`NumericalFault` naming every fault once all epochs are done.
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
from lazyrl.run import tensorboard as tblog
from lazyrl.util.files import atomic_write_bytes
from lazyrl.engine.mbrl import init, lamps_step_seeds
from lazyrl.engine import progress as engine_progress
from lazyrl.engine.numerics import fault_names
from lazyrl.config import Config, config_from_dict
from lazyrl.datasets.format import Exploration
from lazyrl.version import __version__
from lazyrl.errors import CheckpointError, LazyRLError

RUN_FILE = "config.json"
TB_STEP = "real_env_steps"  # the x axis of the TensorBoard events


class NumericalFault(RuntimeError):
  """A NaN or inf appeared in a run (the message names the seed, epoch and quantity).

  ``frozen`` is True when the run trained to its end with the faulty seeds frozen.
  """

  frozen = False


# Real steps between the progress reports from inside a compiled epoch (lazyrl.engine.progress).
PROGRESS_STEPS = 100


def progress_every(config: Config) -> int:
  """The report interval of an epoch with in-epoch progress: :data:`PROGRESS_STEPS` real steps,
  or a tenth of a shorter epoch."""
  return max(1, min(PROGRESS_STEPS, config.epoch_length // 10))


def seed_keys(seeds: Sequence[int]) -> jax.Array:
  return jax.vmap(jax.random.key)(jnp.asarray(list(seeds), dtype=jnp.uint32))


# Module-level jitted functions: one compilation per (config, number of seeds) per process.
_init_shared = jax.jit(jax.vmap(init, in_axes=(None, 0, None)), static_argnums=0)
_init_per_seed = jax.jit(jax.vmap(init, in_axes=(None, 0, 0)), static_argnums=0)


def init_seeds(config: Config, keys: jax.Array, exploration: Exploration | None):
  """The initial states of every seed (``keys`` has one key per seed), jitted: each seed starts from
  its own dataset when ``exploration`` is per seed (:func:`lazyrl.datasets.format.stack_seeds`),
  else from the one shared dataset."""
  if exploration is not None and exploration.per_seed:
    return _init_per_seed(config, keys, exploration)
  return _init_shared(config, keys, exploration)
epoch_seeds = jax.jit(lamps_step_seeds, static_argnums=0, static_argnames="progress_every",
                      donate_argnums=1)  # vmap, one shared clock


@functools.partial(jax.jit, donate_argnums=0)
def _put_seed(states, index, one):
  """``states`` with seed ``index`` set to ``one`` (a frozen seed's last good state), every leaf
  but the shared epoch counter, updated in place."""
  merged = jax.tree.map(lambda a, b: a.at[index].set(b), states, one)
  return merged.replace(epoch=states.epoch)


def make_init(config: Config):
  """``init_states(keys, exploration)``: jitted init of all seeds (vmapped over keys)."""
  return functools.partial(init_seeds, config)


def make_epoch(config: Config, mesh=None, progress_every: int = 0):
  """``epoch(states) -> (states, metrics)``: one compiled epoch of every seed (state donated).

  With a ``mesh`` (:func:`lazyrl.run.sharding.seed_mesh`) every device runs the epoch of its seeds.
  ``progress_every`` > 0 reports the real steps done every that many steps
  (:mod:`lazyrl.engine.progress`).
  """
  extra = _progress_kwargs(progress_every)
  if mesh is not None:
    return functools.partial(sharding.epoch_on_mesh, config, mesh, **extra)
  return functools.partial(epoch_seeds, config, **extra)


def _progress_kwargs(progress_every: int) -> dict:
  """``progress_every`` as a keyword only when it is on: jit keys its cache on the keywords given, so
  an epoch without reports shares one trace with a plain ``epoch_seeds(config, states)`` call."""
  return {"progress_every": progress_every} if progress_every else {}


def compile_epoch(config: Config, states, mesh=None, progress_every: int = 0):
  """The epoch of :func:`make_epoch` compiled ahead of time for ``states`` (``lower().compile()``)."""
  if mesh is None:
    return epoch_seeds.lower(config, states, **_progress_kwargs(progress_every)).compile()
  return sharding.epoch_on_mesh.lower(config, mesh, states, **_progress_kwargs(progress_every)).compile()


def _run_record(config: Config, seeds: Sequence[int], exploration: Exploration | None,
                epochs: int | None = None) -> dict:
  meta = exploration.metadata if exploration is not None else {}
  return {"config": config.to_dict(), "seeds": [int(s) for s in seeds], "lazyrl_version": __version__,
          "epochs": int(config.num_epochs if epochs is None else epochs),
          "exploration": {"env": meta.get("env"), "checksum": meta.get("checksum"),
                          "count": meta.get("count"), "source": meta.get("source"),
                          "per_seed": bool(meta.get("per_seed", False)),
                          **({"checksums": meta["checksums"]} if "checksums" in meta else {})}}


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


def _fault_mask(metrics: dict[str, np.ndarray]) -> np.ndarray:
  return np.nan_to_num(np.asarray(metrics["nonfinite"], np.float64), nan=1.0).astype(np.int64)


def faulty_seeds(metrics: dict[str, np.ndarray]) -> np.ndarray:
  """Per seed: whether its epoch reported a NaN / inf (``nonfinite`` > 0 or a non-finite metric)."""
  bad = _fault_mask(metrics) > 0
  for v in metrics.values():
    bad |= ~np.isfinite(np.asarray(v))
  return bad


def fault_message(metrics: dict[str, np.ndarray], seeds: Sequence[int], epoch: int,
                  among: Sequence[bool] | None = None) -> str | None:
  """``non-finite values (NaN/inf) in seed S (also seeds ...) at epoch E: QUANTITIES`` for the
  faulty seeds (of those ``among`` marks), or None when there is none.

  ``nonfinite`` is the bitmask of ``NONFINITE_QUANTITIES`` set inside the compiled epoch
  (:func:`lazyrl.engine.mbrl.fault_names`): the quantities found first are named first, then
  those that followed within the epoch and any other non-finite metric (of the first such seed).
  """
  mask = _fault_mask(metrics)
  bad = faulty_seeds(metrics)
  if among is not None:
    bad &= np.asarray(among, bool)
  if not bad.any():
    return None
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
  return f"non-finite values (NaN/inf) in {where} at epoch {epoch}: {what}"


def check_finite(metrics: dict[str, np.ndarray], seeds: Sequence[int], epoch: int) -> None:
  """Raises :class:`NumericalFault` naming the first seed, the epoch and the quantities at fault
  (:func:`fault_message`)."""
  message = fault_message(metrics, seeds, epoch)
  if message is not None:
    raise NumericalFault(message)


class _HostKey:
  """A PRNG key array kept on the host: its key data and implementation (a pytree leaf)."""

  def __init__(self, key):
    self.data, self.impl = np.asarray(jax.random.key_data(key)), jax.random.key_impl(key)


def _host(x):
  """A leaf on the host (numpy; a PRNG key as a :class:`_HostKey`)."""
  if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
    return _HostKey(x)
  return np.asarray(x)


def _device(x):
  if isinstance(x, _HostKey):
    return jax.random.wrap_key_data(jnp.asarray(x.data), impl=x.impl)
  if isinstance(x, jax.Array):
    return x
  return jnp.asarray(x)


class Run:
  """One run directory being trained: its config, seeds, states, rows and next epoch.

  Made ready to step by the constructor (a fresh run directory and initial states, or, with
  ``resume=True``, the latest complete checkpoint of ``out_dir``); :meth:`step` trains one epoch
  and writes ``metrics.csv``, ``curve.png``, the TensorBoard events (``tensorboard``) and, every
  ``checkpoint_every`` epochs, a checkpoint.

  ``epochs`` is the run length recorded in ``config.json`` (default: on resume the recorded one,
  else ``config.num_epochs``). ``step_progress`` compiles the epoch with in-epoch progress reports
  (:mod:`lazyrl.engine.progress`; same numbers). With ``stop_on_nonfinite`` a NaN / inf raises
  :class:`NumericalFault` at once; otherwise the faulty seeds are frozen (:meth:`step`).
  """

  def __init__(self, config: Config, seeds: Sequence[int], exploration: Exploration | None, out_dir: str,
               resume: bool = False, overwrite: bool = False, devices: int | None = None,
               epochs: int | None = None, tensorboard: bool = True, step_progress: bool = False,
               stop_on_nonfinite: bool = False):
    self.config, self.seeds, self.out_dir = config, list(seeds), out_dir
    if exploration is not None and exploration.per_seed and exploration.observations.shape[0] != len(seeds):
      raise LazyRLError(f"the per-seed exploration data holds {exploration.observations.shape[0]} datasets "
                        f"for {len(seeds)} seeds")
    self.record = _run_record(config, seeds, exploration, epochs)
    self.ckpt_dir = os.path.join(out_dir, "checkpoints")
    self.stop_on_nonfinite = stop_on_nonfinite
    self.frozen: dict[int, dict] = {}   # seed index -> its last good state (host) and row
    self.faults: list[str] = []         # one message per epoch that froze seeds
    init_states = make_init(config)
    self.mesh = sharding.seed_mesh(devices, len(seeds))
    self.keys = sharding.shard_seeds(seed_keys(seeds), self.mesh)
    self.exploration = exploration
    self.rows: list[dict] = []
    self.epoch = 0
    if resume:
      old = read_run(out_dir)
      # compared as configs: a run recorded before a field was added has that field's default
      if old["config_obj"].to_dict() != self.record["config"] or old["seeds"] != self.record["seeds"]:
        raise CheckpointError(f"{out_dir!r} holds a run of another config or other seeds")
      if epochs is None:
        self.record["epochs"] = int(old.get("epochs", config.num_epochs))
      like = sharding.abstract_on(self.like, self.mesh)  # init's shapes (checks the dataset first)
      if checkpoint.latest_epoch(self.ckpt_dir) is None:
        states = init_states(self.keys, exploration)
      else:
        states, meta = checkpoint.restore(self.ckpt_dir, like, expect={"seeds": self.record["seeds"]})
        saved = config_from_dict(meta["config"]).to_dict() if "config" in meta else self.record["config"]
        if saved != self.record["config"]:
          fields = ", ".join(sorted(k for k in set(saved) | set(self.record["config"])
                                    if saved.get(k) != self.record["config"].get(k)))
          raise CheckpointError(f"checkpoint {meta.get('epoch')} in {self.ckpt_dir} belongs to another run: "
                                f"its config differs ({fields})")
        self.epoch = int(meta["epoch"])
        self.rows = [dict(r, frozen=r.get("frozen", 0.0)) for r in meta["rows"]]
        self.faults = list(meta.get("faults", []))
        for i, seed in enumerate(self.seeds):
          mine = [r for r in self.rows if r["seed"] == seed]
          if mine and mine[-1]["frozen"]:
            self.frozen[i] = {"state": jax.tree.map(lambda x: _host(x[i]), states), "row": dict(mine[-1])}
    else:
      prepare_dir(out_dir, self.record, overwrite)
      states = init_states(self.keys, exploration)
    self.states = sharding.shard_seeds(states, self.mesh)
    self.progress_every = progress_every(config) if step_progress else 0
    self.epoch_fn = make_epoch(config, self.mesh, self.progress_every)
    self.title = f"{config.algo} on {config.env}"
    self.tb = None
    if tensorboard:
      self.tb = tblog.TensorBoardLog(out_dir, self.seeds, config=self.record["config"],
                                     kept_rows=self._tb_rows(self.rows), step_key=TB_STEP)
      self.tb.write_rows(self._tb_rows(self.rows))  # rows an interrupted session had not written

  @functools.cached_property
  def like(self):
    """The shapes and dtypes of the run's state (``jax.eval_shape`` of its init)."""
    return jax.eval_shape(make_init(self.config), self.keys, self.exploration)

  def _tb_rows(self, rows):
    """Rows with the x axis of TensorBoard: real env steps (``env_steps`` / the logging multiplier)."""
    mult = self.config.env_steps_multiplier
    return [dict(r, **{TB_STEP: int(round(r["env_steps"] / mult))}) for r in rows]

  def precompile(self) -> float:
    """Compiles the epoch ahead of time and uses it; the seconds it took."""
    t0 = time.perf_counter()
    self.epoch_fn = compile_epoch(self.config, self.states, self.mesh, self.progress_every)
    return time.perf_counter() - t0

  def _last_good(self, index: int) -> dict:
    """The state a seed freezes at: its slice of the latest checkpoint (on the host), or its
    initial state before the first checkpoint."""
    if checkpoint.latest_epoch(self.ckpt_dir) is not None:
      return checkpoint.restore_seed(self.ckpt_dir, self.like, index)
    one = init_seeds(self.config, seed_keys(self.seeds[index:index + 1]),
                     None if self.exploration is None else self.exploration.seeds_slice(index, index + 1))
    return jax.tree.map(lambda x: _host(x[0]), one)

  def _freeze(self, metrics: dict[str, np.ndarray], epoch: int) -> None:
    """Freezes the seeds whose epoch was not finite (those not frozen yet) and records the fault;
    raises :class:`NumericalFault` (before any file of the epoch is written) when no seed is left."""
    live = np.asarray([i not in self.frozen for i in range(len(self.seeds))])
    message = fault_message(metrics, self.seeds, epoch, among=live)
    if message is None:
      return
    new = np.flatnonzero(faulty_seeds(metrics) & live).tolist()
    if len(new) == int(live.sum()):  # every seed is at fault: stop now, as with stop_on_nonfinite
      raise NumericalFault("; ".join(self.faults + [message]))
    masks = _fault_mask(metrics)
    for i in new:
      mine = [r for r in self.rows if r["seed"] == self.seeds[i]]
      row = dict(mine[-1]) if mine else {k: float(np.asarray(v)[i]) for k, v in sorted(metrics.items())}
      row.update(frozen=1.0, nonfinite=float(masks[i]))
      self.frozen[i] = {"state": self._last_good(i), "row": row}
    self.faults.append(message)
    names = ", ".join(str(self.seeds[i]) for i in new)
    print(f"lazyrl: {message}; seed{'s' if len(new) > 1 else ''} {names} frozen at the last good state, "
          f"the other seeds go on", file=sys.stderr, flush=True)

  def step(self, epochs: int, checkpoint_every: int = 1) -> dict[str, np.ndarray]:
    """Trains epoch ``self.epoch`` of every seed and writes the run's files; the epoch's metrics.

    A seed whose epoch reports NaN / inf (``nonfinite``, or a non-finite metric) is frozen: its
    state is put back to its last good checkpointed state (read on the host) after this and every
    later epoch, and its rows repeat its last good row with ``frozen`` = 1 and ``nonfinite`` its
    fault mask. With ``stop_on_nonfinite`` the fault raises :class:`NumericalFault` instead,
    before any file of the epoch is written.
    """
    epoch = self.epoch
    t0 = time.perf_counter()
    self.states, metrics = self.epoch_fn(self.states)
    metrics = jax.device_get(metrics)
    if self.stop_on_nonfinite:
      check_finite(metrics, self.seeds, epoch)
    else:
      self._freeze(metrics, epoch)
    for i, f in self.frozen.items():
      one = jax.tree.map(_device, f["state"])
      self.states = _put_seed(self.states, jnp.int32(i), one)
    if self.frozen:
      self.states = sharding.shard_seeds(self.states, self.mesh)
    new_rows = [dict(r, frozen=0.0) for r in runlog.rows_from_metrics(metrics, self.seeds, epoch)]
    for i, f in self.frozen.items():
      new_rows[i] = dict(f["row"], epoch=epoch)
    for r in new_rows:
      r["wall_s"] = time.perf_counter() - t0
    self.rows.extend(new_rows)
    try:
      if (epoch + 1) % checkpoint_every == 0 or epoch + 1 == epochs:  # first: a failed write changes no file
        checkpoint.save(self.ckpt_dir, epoch + 1, self.states,
                        {"rows": self.rows, "seeds": self.seeds, "config": self.record["config"],
                         "faults": self.faults})
      self._update_record()
      runlog.write_csv(os.path.join(self.out_dir, "metrics.csv"), self.rows)
      panels = ("eval_return", "success_rate") if "success_rate" in metrics else ("eval_return",)
      if plotting.PDAM_PANEL[0] in metrics:
        panels += (plotting.PDAM_PANEL,)
      plotting.plot_curves(os.path.join(self.out_dir, "curve.png"), self.rows, self.title, panels)
      if self.tb is not None:
        self.tb.write_rows(self._tb_rows(new_rows))
    except OSError as e:  # metrics.csv / curve.png (checkpoint writes raise CheckpointError)
      raise LazyRLError(f"could not write to {self.out_dir}: {e.strerror or e}") from None
    self.epoch = epoch + 1
    return metrics

  def _update_record(self) -> None:
    """Rewrites ``config.json`` when the run length changed (``--resume DIR --epochs N``)."""
    path = os.path.join(self.out_dir, RUN_FILE)
    with open(path) as f:
      old = json.load(f)
    if old.get("epochs") != self.record["epochs"]:
      atomic_write_bytes(path, json.dumps(dict(old, epochs=self.record["epochs"]), indent=2,
                                          sort_keys=True).encode())

  def close(self) -> None:
    if self.tb is not None:
      self.tb.close()


def train(config: Config, seeds: Sequence[int], exploration: Exploration | None, out_dir: str,
          epochs: int | None = None, resume: bool = False, overwrite: bool = False,
          progress: bool = True, checkpoint_every: int = 1, devices: int | None = None,
          budget_s: float | None = None, tensorboard: bool = True, step_progress: bool = False,
          stop_on_nonfinite: bool = False) -> list[dict]:
  """Trains ``config`` for every seed in one program; returns the metrics rows.

  ν is the first ``config.nu_size`` rows of ``exploration``: the config is used as given. To use a
  larger dataset whole, as ``scripts/train.py`` does unless ``expert_size`` is set, pass
  ``lazyrl.run.launch.expert_size_from_dataset(config, exploration)`` (or train through
  :mod:`lazyrl.run.launch`). With ``resume=True`` the run in ``out_dir`` continues from its latest
  complete checkpoint to ``epochs`` (default: the run length it was started with) and gives the
  same metrics as an uninterrupted run. ``devices`` (default: all local devices, which must divide
  the number of seeds) spreads the seeds over a 1-D mesh (:mod:`lazyrl.run.sharding`).
  ``budget_s``, ``progress``: see :func:`train_interleaved`; ``tensorboard``, ``step_progress``,
  ``stop_on_nonfinite``: see :class:`Run`. A frozen seed raises :class:`NumericalFault` at the end.
  """
  run = Run(config, seeds, exploration, out_dir, resume=resume, overwrite=overwrite, devices=devices,
            epochs=epochs, tensorboard=tensorboard, step_progress=step_progress,
            stop_on_nonfinite=stop_on_nonfinite)
  train_interleaved([run], run.record["epochs"], progress=progress, checkpoint_every=checkpoint_every,
                    budget_s=budget_s, precompile=False)
  return run.rows


class _Bar:
  """The progress bar: real env steps of every run (``tqdm``), moved by the epochs' in-epoch
  reports (:mod:`lazyrl.engine.progress`) and set exactly after each epoch."""

  def __init__(self, runs, epochs: int):
    from tqdm.auto import tqdm  # pylint: disable=import-outside-toplevel
    self.runs = runs
    steps = lambda r: _epoch_steps(r)
    total = sum(max(epochs, r.epoch) * steps(r) for r in runs)
    self.bar = tqdm(total=total, initial=sum(r.epoch * steps(r) for r in runs), unit="step", file=sys.stderr,
                    dynamic_ncols=True, unit_scale=True,
                    desc=runs[0].title if len(runs) == 1 else f"{len(runs)} runs")
    self.base = self.bar.n

  def start(self, run) -> None:
    self.base = sum(r.epoch * _epoch_steps(r) for r in self.runs)

  def inside(self, steps: int) -> None:
    """An in-epoch report: ``steps`` real steps of the current epoch done."""
    target = self.base + steps
    if target > self.bar.n:
      self.bar.update(target - self.bar.n)

  def done(self, run, metrics) -> None:
    post = runlog.progress_text(metrics)
    self.bar.set_postfix(post if len(self.runs) == 1 else {"run": run.config.algo, **post}, refresh=False)
    self.bar.update(sum(r.epoch * _epoch_steps(r) for r in self.runs) - self.bar.n)

  def close(self) -> None:
    self.bar.close()


def _epoch_steps(run) -> int:
  config = getattr(run, "config", None)
  return int(getattr(config, "epoch_length", 1))


def train_interleaved(runs: Sequence[Run], epochs: int, progress: bool = True, checkpoint_every: int = 1,
                      budget_s: float | None = None, precompile: bool = True) -> bool:
  """Trains several runs in one process, epoch by epoch in turn (round robin), until ``epochs``.

  The runs stay in lockstep (a round steps every run at the lowest epoch), so a comparison stopped
  at any point has the same number of epochs for every run, and one process pays the imports
  and the datasets once, where separate processes sharing a GPU are time-sliced. With
  ``precompile`` the epochs are compiled first, one after another (compiling them in threads was
  tried: on an H100 host six compiles in two such processes took ~250 s, about their serial sum),
  with a line on stderr before and after. ``progress``: a bar of real env steps on stderr, moved
  within an epoch by runs made with ``step_progress``. ``budget_s`` (seconds from the call) stops
  before a round that would overrun it, judged by the previous round's wall time. Returns True
  when every run reached ``epochs``; a run with frozen seeds (:meth:`Run.step`) raises
  :class:`NumericalFault` naming every fault once the others are done.
  """
  t_start = time.perf_counter()
  todo_runs = [r for r in runs if r.epoch < epochs]
  if precompile and todo_runs:
    print("lazyrl: compiling the epoch" + ("s" if len(todo_runs) > 1 else "") + "…", file=sys.stderr, flush=True)
    secs = [r.precompile() for r in todo_runs]
    print("lazyrl: compiled " + ", ".join(f"{r.title} ({s:.0f} s)" for r, s in zip(todo_runs, secs))
          + f" in {time.perf_counter() - t_start:.0f} s", file=sys.stderr, flush=True)
  bar = _Bar(runs, epochs) if progress and runs else None
  last_round = None
  listening = engine_progress.listen(bar.inside if bar is not None else (lambda steps: None))
  try:
    with listening:
      while True:
        todo = [r for r in runs if r.epoch < epochs]
        if not todo:
          break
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
          if bar is not None:
            bar.start(run)
          try:
            metrics = run.step(epochs, checkpoint_every)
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
      if hasattr(run, "close"):
        run.close()
  faulty = [r for r in runs if getattr(r, "faults", None)]
  if faulty:
    fault = NumericalFault(_faults_text(faulty, len(runs) > 1))
    fault.frozen = True
    raise fault
  return True


def _faults_text(runs, several: bool) -> str:
  """Every fault of the runs, and which seeds went on."""
  parts = []
  for r in runs:
    frozen = ", ".join(str(r.seeds[i]) for i in sorted(r.frozen))
    what = "; ".join(r.faults)
    parts.append((f"{r.title}: " if several else "") + f"{what} (seed{'s' if len(r.frozen) > 1 else ''} "
                 f"{frozen} frozen at the last good state, rows with frozen=1 in metrics.csv; the other "
                 f"seeds trained to the end)")
  return "; ".join(parts)


def final_state(config: Config, seeds: Sequence[int], exploration: Exploration | None, out_dir: str):
  """The latest checkpointed states of a run (for analysis and tests)."""
  like = jax.eval_shape(make_init(config), seed_keys(seeds), exploration)
  return checkpoint.restore(os.path.join(out_dir, "checkpoints"), like)[0]


def default_out_dir(*configs: Config) -> str:
  """``runs/ENV-ALGO[-ALGO...]-TIME``: a run's directory, or the parent of interleaved runs."""
  algos = "-".join(c.algo for c in configs)
  return os.path.join("runs", f"{configs[0].env}-{algos}-{time.strftime('%Y%m%d-%H%M%S')}")
