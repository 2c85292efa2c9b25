"""Driving a multi-seed run: one compiled epoch for all seeds, metrics, plots, checkpoints, resume.

``scripts/train.py`` is a thin command line over :func:`train`. A run directory holds
``config.json`` (the config and the seeds), ``metrics.csv`` (one row per seed per epoch),
``curve.png`` (refreshed every epoch) and ``checkpoints/`` (orbax, see :mod:`lazyrl.checkpoint`).
"""
from __future__ import annotations

import functools
import json
import os
import sys
import time
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from lazyrl import checkpoint
from lazyrl import logging as runlog
from lazyrl import plotting
from lazyrl import sharding
from lazyrl.algorithms.mbrl import fault_names, init, lamps_step, lamps_step_seeds
from lazyrl.config import Config, config_from_dict
from lazyrl.data.exploration import Exploration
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

  With a ``mesh`` (:func:`lazyrl.sharding.seed_mesh`) every device runs the epoch of its seeds.
  """
  if mesh is not None:
    return functools.partial(sharding.epoch_on_mesh, config, mesh)
  return functools.partial(epoch_seeds, config)


def _run_record(config: Config, seeds: Sequence[int], exploration: Exploration | None) -> dict:
  meta = exploration.metadata if exploration is not None else {}
  from lazyrl import __version__  # pylint: disable=import-outside-toplevel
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
  runlog.atomic_write_bytes(path, json.dumps(record, indent=2, sort_keys=True).encode())


def check_finite(metrics: dict[str, np.ndarray], seeds: Sequence[int], epoch: int) -> None:
  """Raises :class:`NumericalFault` naming the first seed, the epoch and the quantities at fault.

  ``nonfinite`` is the bitmask of ``NONFINITE_QUANTITIES`` set inside the compiled epoch
  (:func:`lazyrl.algorithms.mbrl.fault_names`): the quantities found first are named first, then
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


def train(config: Config, seeds: Sequence[int], exploration: Exploration | None, out_dir: str,
          epochs: int | None = None, resume: bool = False, overwrite: bool = False,
          progress: bool = True, checkpoint_every: int = 1, devices: int | None = None) -> list[dict]:
  """Trains ``config`` for every seed in one program; returns the metrics rows.

  With ``resume=True`` the run in ``out_dir`` continues from its latest complete checkpoint and
  gives the same metrics as an uninterrupted run. ``devices`` (default: all local devices, which
  must divide the number of seeds) spreads the seeds over a 1-D mesh (:mod:`lazyrl.sharding`).
  """
  epochs = config.num_epochs if epochs is None else epochs
  record = _run_record(config, seeds, exploration)
  ckpt_dir = os.path.join(out_dir, "checkpoints")
  init_states = make_init(config)
  mesh = sharding.seed_mesh(devices, len(seeds))
  keys = sharding.shard_seeds(seed_keys(seeds), mesh)
  rows: list[dict] = []
  start = 0
  if resume:
    old = read_run(out_dir)
    if old["config"] != record["config"] or old["seeds"] != record["seeds"]:
      raise CheckpointError(f"{out_dir!r} holds a run of another config or other seeds")
    like = sharding.abstract_on(jax.eval_shape(init_states, keys, exploration), mesh)
    if checkpoint.latest_epoch(ckpt_dir) is None:
      states = init_states(keys, exploration)
    else:
      states, meta = checkpoint.restore(ckpt_dir, like,
                                        expect={"config": record["config"], "seeds": record["seeds"]})
      start = int(meta["epoch"])
      rows = meta["rows"]
  else:
    prepare_dir(out_dir, record, overwrite)
    states = init_states(keys, exploration)
  states = sharding.shard_seeds(states, mesh)
  epoch_fn = make_epoch(config, mesh)
  title = f"{config.algo} on {config.env}"
  bar = None
  if progress:
    from tqdm.auto import tqdm  # pylint: disable=import-outside-toplevel
    bar = tqdm(total=epochs, initial=start, desc=title, unit="epoch", file=sys.stderr, dynamic_ncols=True)
  try:
    for epoch in range(start, epochs):
      t0 = time.perf_counter()
      states, metrics = epoch_fn(states)
      metrics = jax.device_get(metrics)
      check_finite(metrics, seeds, epoch)
      new_rows = runlog.rows_from_metrics(metrics, seeds, epoch)
      for r in new_rows:
        r["wall_s"] = time.perf_counter() - t0
      rows.extend(new_rows)
      if (epoch + 1) % checkpoint_every == 0 or epoch + 1 == epochs:  # first: a failed write changes no file
        checkpoint.save(ckpt_dir, epoch + 1, states,
                        {"rows": rows, "seeds": list(seeds), "config": record["config"]})
      runlog.write_csv(os.path.join(out_dir, "metrics.csv"), rows)
      panels = ("eval_return", "success_rate") if "success_rate" in metrics else ("eval_return",)
      if plotting.PDAM_PANEL[0] in metrics:
        panels += (plotting.PDAM_PANEL,)
      plotting.plot_curves(os.path.join(out_dir, "curve.png"), rows, title, panels)
      if bar is not None:
        bar.set_postfix(runlog.progress_text(metrics))
        bar.update(1)
  except OSError as e:  # metrics.csv / curve.png (checkpoint writes raise CheckpointError)
    raise LazyRLError(f"could not write to {out_dir}: {e.strerror or e}") from None
  finally:
    if bar is not None:
      bar.close()
  return rows


def final_state(config: Config, seeds: Sequence[int], exploration: Exploration | None, out_dir: str):
  """The latest checkpointed states of a run (for analysis and tests)."""
  like = jax.eval_shape(make_init(config), seed_keys(seeds), exploration)
  return checkpoint.restore(os.path.join(out_dir, "checkpoints"), like)[0]


def default_out_dir(config: Config) -> str:
  return os.path.join("runs", f"{config.env}-{config.algo}-{time.strftime('%Y%m%d-%H%M%S')}")
