"""The compiled programs of a run: the init and the epoch of all its seeds, jitted once per config.

Every seed's state is one slice of a seed-batched :class:`~lazyrl.engine.mbrl.TrainingState`; the
epoch is :func:`lazyrl.engine.mbrl.lamps_step_seeds` (vmapped, one shared clock), on one device or
on a mesh of them (:mod:`lazyrl.run.sharding`).
"""
from __future__ import annotations

import concurrent.futures
import functools
import time
from typing import Sequence

import jax
import jax.numpy as jnp

from lazyrl.run import program_cache, sharding
from lazyrl.engine.mbrl import init, lamps_step_seeds
from lazyrl.config import Config
from lazyrl.datasets.format import Exploration

def seed_keys(seeds: Sequence[int]) -> jax.Array:
  return jax.vmap(jax.random.key)(jnp.asarray(list(seeds), dtype=jnp.uint32))


# Module-level jitted functions: one compilation per (config, number of seeds) per process.
_init_shared = jax.jit(jax.vmap(init, in_axes=(None, 0, None)), static_argnums=0)
_init_per_seed = jax.jit(jax.vmap(init, in_axes=(None, 0, 0)), static_argnums=0)


def _init_program(exploration: Exploration | None):
  return _init_per_seed if exploration is not None and exploration.per_seed else _init_shared


def _cached_init(config: Config, keys, exploration: Exploration | None):
  """``(exported, call)`` of the init from :mod:`lazyrl.run.program_cache` (its directory is set)."""
  return program_cache.program("init", config, functools.partial(_init_program(exploration), config),
                               (keys, exploration))


def init_seeds(config: Config, keys: jax.Array, exploration: Exploration | None):
  """The initial states of every seed (``keys`` has one key per seed), jitted: each seed starts from
  its own dataset when ``exploration`` is per seed (:func:`lazyrl.datasets.format.stack_seeds`),
  else from the one shared dataset. With a program cache, the init traced by an earlier process."""
  if program_cache.directory() is not None and _single_device(keys):
    return _cached_init(config, keys, exploration)[1](keys, exploration)
  return _init_program(exploration)(config, keys, exploration)


def _single_device(x) -> bool:
  """True unless ``x`` is spread over several devices (a mesh of seeds: traced in-process)."""
  sharding_ = getattr(x, "sharding", None)
  return sharding_ is None or len(sharding_.device_set) == 1


def init_on(mesh, config: Config, seeds: Sequence[int], exploration: Exploration | None):
  """:func:`init_seeds` of ``seeds`` with their keys on ``mesh`` (None: one device)."""
  return init_seeds(config, sharding.shard_seeds(seed_keys(seeds), mesh), exploration)


epoch_seeds = jax.jit(lamps_step_seeds, static_argnums=0, donate_argnums=1)  # vmap, one shared clock


@functools.partial(jax.jit, donate_argnums=0)
def put_seed(states, index, one):
  """``states`` with seed ``index`` set to ``one`` (a frozen seed's last good state), every leaf
  but the shared epoch counter, updated in place."""
  merged = jax.tree.map(lambda a, b: a.at[index].set(b), states, one)
  return merged.replace(epoch=states.epoch)


def make_init(config: Config):
  """``init_states(keys, exploration)``: jitted init of all seeds (vmapped over keys)."""
  return functools.partial(init_seeds, config)


def state_shapes(config: Config, seeds: Sequence[int], exploration: Exploration | None):
  """The shapes and dtypes of the seeds' state (``jax.eval_shape`` of their init)."""
  if program_cache.directory() is not None:
    return program_cache.result_shapes(_cached_init(config, seed_keys(seeds), exploration)[0])
  return jax.eval_shape(make_init(config), seed_keys(seeds), exploration)


def make_epoch(config: Config, mesh=None):
  """``epoch(states) -> (states, metrics)``: one compiled epoch of every seed (state donated).

  With a ``mesh`` (:func:`lazyrl.run.sharding.seed_mesh`) every device runs the epoch of its seeds.
  """
  if mesh is not None:
    return functools.partial(sharding.epoch_on_mesh, config, mesh)
  return functools.partial(epoch_seeds, config)


def cached_epoch(config: Config, states):
  """``(exported, call)`` of the epoch from :mod:`lazyrl.run.program_cache` (its directory is set),
  ``states`` donated."""
  return program_cache.program("epoch", config, functools.partial(lamps_step_seeds, config), (states,),
                               donate=(0,))


def compile_epoch(config: Config, states, mesh=None):
  """The epoch of :func:`make_epoch` compiled ahead of time for ``states`` (``lower().compile()``)."""
  if mesh is None and program_cache.directory() is not None:
    return cached_epoch(config, states)[1].lower(states).compile()
  if mesh is None:
    return epoch_seeds.lower(config, states).compile()
  return sharding.epoch_on_mesh.lower(config, mesh, states).compile()


# Background compiles of epochs (:func:`compile_epoch_soon`): XLA compiles without holding the GIL.
_COMPILES = concurrent.futures.ThreadPoolExecutor(max_workers=4, thread_name_prefix="lazyrl-compile")


def compile_epoch_soon(config: Config, like, mesh=None) -> concurrent.futures.Future:
  """:func:`compile_epoch` for the state shapes ``like`` in a background thread, so that it
  overlaps what the caller does next (the init's own compile and run): a future of
  ``(compiled epoch, seconds)``."""
  def work():
    t0 = time.perf_counter()
    return compile_epoch(config, like, mesh), time.perf_counter() - t0
  return _COMPILES.submit(work)
