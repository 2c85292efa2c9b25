"""Seeds across several devices: the seed axis of the state on a 1-D device mesh.

Every leaf of the seed-batched :class:`~lazyrl.engine.mbrl.TrainingState` has the seed axis
first and seeds never exchange data, so the state is placed with ``NamedSharding(mesh, P("seeds"))``
and the epoch is ``shard_map`` of the one-device epoch (``programs.epoch_seeds``): each device runs
it on its own seeds, with no communication between devices (the compiled epoch holds no
collective). Plain jit propagation would instead all-reduce the stop flag of every vmapped
``while_loop`` (MJX's solver, the model-fit loop) across devices at each iteration. One device
means no mesh: the one-device program is used unchanged.
"""
from __future__ import annotations

import functools
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from lazyrl.engine.mbrl import lamps_step_seeds
from lazyrl.errors import LazyRLError

AXIS = "seeds"


def device_count(devices: int | None, num_seeds: int) -> int:
  """The number of devices to use (``None``: all local ones), checked against ``num_seeds``.

  Raises :class:`LazyRLError` when it exceeds the local device count or the seeds are not a
  multiple of it.
  """
  available = jax.local_device_count()
  n = available if devices is None else int(devices)
  if n < 1:
    raise LazyRLError(f"--devices must be >= 1, got {n}")
  if n > available:
    raise LazyRLError(f"--devices {n} asks for more devices than the {available} available "
                      f"({jax.local_devices()[0].platform}); pass --devices 1..{available}")
  if num_seeds % n:
    what = "all local devices" if devices is None else "--devices"
    raise LazyRLError(f"{num_seeds} seeds is not a multiple of {n} devices ({what}); "
                      f"pass a seed count that is a multiple of {n}, or --devices with a divisor of {num_seeds}")
  return n


def seed_mesh(devices: int | None, num_seeds: int) -> Mesh | None:
  """A 1-D mesh (axis ``"seeds"``) over the first local devices, or None for one device."""
  n = device_count(devices, num_seeds)
  if n == 1:
    return None
  return Mesh(np.asarray(jax.local_devices()[:n]), (AXIS,))


def leaf_sharding(mesh: Mesh, leaf: Any) -> NamedSharding:
  """Where a state leaf lives on ``mesh``: its seed axis split over the devices.

  Zero-size leaves (e.g. MuJoCo fields of a model without actuators) are replicated, which is
  how XLA returns them, so the epoch's inputs and outputs agree and it compiles once.
  """
  return NamedSharding(mesh, P() if np.prod(leaf.shape) == 0 else P(AXIS))


def shard_seeds(tree: Any, mesh: Mesh | None) -> Any:
  """Places every leaf's leading (seed) axis on ``mesh``; the tree is returned as is for None."""
  if mesh is None:
    return tree
  return jax.device_put(tree, jax.tree.map(lambda x: leaf_sharding(mesh, x), tree))


def abstract_on(tree: Any, mesh: Mesh | None) -> Any:
  """``jax.ShapeDtypeStruct``s of ``tree`` with the shardings of ``mesh`` (restore targets; none
  for a None mesh: :func:`lazyrl.run.checkpoint.restore` then uses the default device)."""
  return jax.tree.map(lambda x: jax.ShapeDtypeStruct(
      x.shape, x.dtype, sharding=None if mesh is None else leaf_sharding(mesh, x),
      weak_type=getattr(x, "weak_type", False)), tree)


def devices_of(tree: Any) -> int:
  """The largest number of devices any leaf of ``tree`` spans (1 for an unsharded state)."""
  return max(len(leaf.sharding.device_set) for leaf in jax.tree.leaves(tree))


def _epoch_shards(config, mesh: Mesh, states):
  """:func:`lazyrl.engine.mbrl.lamps_step_seeds` on each device's seeds. ``check_vma=False``: loops
  such as ``jax_utils.maybe`` carry a flag that is per-device in and device-invariant out."""
  local = functools.partial(lamps_step_seeds, config)
  return jax.shard_map(local, mesh=mesh, in_specs=P(AXIS), out_specs=P(AXIS),
                       check_vma=False)(states)


# One compilation per (config, mesh): every device runs the one-device epoch on its own seeds.
epoch_on_mesh = jax.jit(_epoch_shards, static_argnums=(0, 1), donate_argnums=2)
