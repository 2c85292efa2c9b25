"""Checkpoints of the whole (seed-batched) training state with orbax, written atomically.

Layout of a run directory's ``checkpoints/``: one orbax step directory per saved epoch, each with
two items: ``state`` (the :class:`~lazyrl.engine.mbrl.TrainingState` pytree, all seeds) and
``meta`` (JSON: lazyrl version, format, config, seeds, epoch and the metrics history up to that
epoch, so that ``metrics.csv`` can be rebuilt exactly on resume). Orbax writes a step into a
temporary directory and renames it when complete, so a crash mid-write leaves the previous step as
the latest; the unfinished temporary directory is ignored (with a warning) and removed.

Testing aid: with ``LAZYRL_TEST_CHECKPOINT_PAUSE=STEP:SECONDS`` in the environment, the write of
step ``STEP`` sleeps ``SECONDS`` after all its files are written and before it is committed
(renamed), printing one line to stderr first, so a test can kill the process mid-write. Unset (the
default), orbax's own temporary-path class is used unchanged.
"""
from __future__ import annotations

import asyncio
import os
import sys
import shutil
import warnings
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

from lazyrl.version import __version__
from lazyrl.errors import CheckpointError

FORMAT = 1
_TMP_MARK = ".orbax-checkpoint-tmp"

PAUSE_ENV = "LAZYRL_TEST_CHECKPOINT_PAUSE"


def _pausing_tmp_class():
  """The test hook of the module docstring: None unless ``$LAZYRL_TEST_CHECKPOINT_PAUSE`` is set."""
  spec = os.environ.get(PAUSE_ENV)
  if not spec:
    return None
  step, _, seconds = spec.partition(":")
  try:
    step, seconds = int(step), float(seconds)
  except ValueError:
    raise CheckpointError(f"{PAUSE_ENV} must be STEP:SECONDS, got {spec!r}") from None

  class PausingTemporaryPath(ocp.path.atomicity.AtomicRenameTemporaryPath):
    async def finalize(self, *args, **kwargs):
      if self.get_final().name == str(step):
        print(f"lazyrl: {PAUSE_ENV}: step {step} written, pausing {seconds} s before its commit",
              file=sys.stderr, flush=True)
        await asyncio.sleep(seconds)
      return await super().finalize(*args, **kwargs)

  return PausingTemporaryPath


def _manager(directory: str, keep: int = 2) -> ocp.CheckpointManager:
  options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True,
                                         enable_async_checkpointing=False,
                                         temporary_path_class=_pausing_tmp_class())
  return ocp.CheckpointManager(os.path.abspath(directory), options=options,
                               item_names=("state", "meta"))


def partial_checkpoints(directory: str) -> list[str]:
  """Unfinished (temporary) step directories left by an interrupted write."""
  if not os.path.isdir(directory):
    return []
  return sorted(os.path.join(directory, n) for n in os.listdir(directory) if _TMP_MARK in n)


def _drop_partials(directory: str) -> None:
  for p in partial_checkpoints(directory):
    warnings.warn(f"ignoring an incomplete checkpoint left by an interrupted write: {p}", stacklevel=3)
    shutil.rmtree(p, ignore_errors=True)


def _stored_leaves(state: Any) -> dict[str, Any]:
  """The non-empty leaves by flat index (orbax refuses zero-size arrays, e.g. MBPO's empty ν)."""
  return {str(i): leaf for i, leaf in enumerate(jax.tree.leaves(state)) if leaf.size > 0}


def save(directory: str, epoch: int, state: Any, meta: dict[str, Any], keep: int = 2) -> None:
  """Saves ``state`` and ``meta`` as step ``epoch`` (epochs completed); returns when on disk."""
  _drop_partials(directory)
  meta = dict(meta, lazyrl_version=__version__, checkpoint_format=FORMAT, epoch=int(epoch))
  mngr = _manager(directory, keep)
  try:
    mngr.save(int(epoch), args=ocp.args.Composite(state=ocp.args.StandardSave(_stored_leaves(state)),
                                                   meta=ocp.args.JsonSave(meta)), force=True)
    mngr.wait_until_finished()
  except OSError as e:
    raise CheckpointError(f"could not write checkpoint {epoch} to {directory}: {e.strerror or e}") from None
  finally:
    mngr.close()


def latest_epoch(directory: str) -> int | None:
  """The newest complete checkpoint's epoch, or None."""
  if not os.path.isdir(directory):
    return None
  _drop_partials(directory)
  mngr = _manager(directory)
  try:
    return mngr.latest_step()
  finally:
    mngr.close()


def read_meta(directory: str, epoch: int | None = None) -> dict[str, Any]:
  epoch = latest_epoch(directory) if epoch is None else epoch
  if epoch is None:
    raise CheckpointError(f"no complete checkpoint in {directory}")
  mngr = _manager(directory)
  try:
    return mngr.restore(epoch, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
  except Exception as e:  # orbax raises several types for damaged steps
    raise CheckpointError(f"checkpoint {epoch} in {directory} is unreadable ({type(e).__name__})") from None
  finally:
    mngr.close()


def _differences(a: Any, b: Any) -> str:
  if isinstance(a, dict) and isinstance(b, dict):
    return ", ".join(sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k)))
  return f"{a!r} vs {b!r}"


def _target_sharding(x: Any) -> jax.sharding.Sharding:
  """Where a restored leaf goes: the sharding of its ``like`` leaf, else the default device."""
  s = getattr(x, "sharding", None)
  return s if isinstance(s, jax.sharding.Sharding) else jax.sharding.SingleDeviceSharding(jax.local_devices()[0])


class HostKey:
  """A PRNG key array kept on the host: its key data and implementation (a pytree leaf)."""

  def __init__(self, key: jax.Array):
    self.data, self.impl = np.asarray(jax.random.key_data(key)), jax.random.key_impl(key)


def to_host(x: Any) -> np.ndarray | HostKey:
  """A leaf on the host: numpy, a PRNG key as a :class:`HostKey`."""
  if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
    return HostKey(x)
  return np.asarray(x)


def to_device(x: Any) -> jax.Array:
  """A leaf of :func:`to_host` (or any array) on the default device, uncommitted like a fresh jit
  output; a device array stays as it is."""
  if isinstance(x, HostKey):
    return jax.random.wrap_key_data(jnp.asarray(x.data), impl=x.impl)
  if isinstance(x, jax.Array):
    return x
  return jnp.asarray(x)


def _uncommitted(x: jax.Array) -> jax.Array:
  """``x`` on the default device, uncommitted like a fresh jit output (one compiled epoch for both)."""
  return to_device(to_host(x))


def _read_state(directory: str, epoch: int, abstract: dict[str, Any]) -> dict[str, Any]:
  """The stored leaves of step ``epoch`` as ``abstract`` (from :func:`_stored_leaves`) describes them."""
  mngr = _manager(directory)
  try:
    stored = mngr.restore(int(epoch), args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract)))["state"]
    if set(stored) != set(abstract) or any(stored[k].shape != abstract[k].shape for k in abstract):
      raise ValueError("structure mismatch")
  except Exception as e:  # shape / structure mismatch or damaged files
    raise CheckpointError(
        f"checkpoint {epoch} in {directory} does not match this config's state ({type(e).__name__})") from None
  finally:
    mngr.close()
  return stored


def restore(directory: str, like: Any, epoch: int | None = None,
            expect: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
  """Restores the state (with the structure, shapes and dtypes of ``like``) and its meta.

  ``like`` may be concrete arrays or ``jax.ShapeDtypeStruct``s (``jax.eval_shape`` of the init).
  Each array is restored with its ``like`` leaf's sharding, or (a leaf without one) onto the
  default device, uncommitted; so a checkpoint written on N devices restores on any device count.
  Raises :class:`CheckpointError` when there is no checkpoint, it comes from another lazyrl
  version or format, a meta entry differs from ``expect`` (e.g. ``{"config": ..., "seeds": ...}``;
  entries the checkpoint lacks are not checked), or its arrays do not match ``like``.
  """
  meta = read_meta(directory, epoch)
  if meta.get("checkpoint_format") != FORMAT or meta.get("lazyrl_version") != __version__:
    raise CheckpointError(
        f"checkpoint in {directory} was written by lazyrl {meta.get('lazyrl_version')!r} "
        f"(format {meta.get('checkpoint_format')!r}); this is lazyrl {__version__} (format {FORMAT})")
  for name, want in (expect or {}).items():
    if name in meta and meta[name] != want:
      raise CheckpointError(f"checkpoint {meta.get('epoch')} in {directory} belongs to another run: its "
                            f"{name} differs ({_differences(meta[name], want)})")
  epoch = int(meta["epoch"])
  placed = jax.tree.map(lambda x: isinstance(getattr(x, "sharding", None), jax.sharding.Sharding), like)
  leaves, treedef = jax.tree.flatten(jax.tree.map(
      lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=_target_sharding(x)), like))
  stored = _read_state(directory, epoch, _stored_leaves(leaves))
  full = [stored[str(i)] if str(i) in stored else jnp.zeros(x.shape, x.dtype) for i, x in enumerate(leaves)]
  full = [jax.device_put(a, x.sharding) if p else _uncommitted(a)
          for a, x, p in zip(full, leaves, jax.tree.leaves(placed))]
  return jax.tree.unflatten(treedef, full), meta


def restore_seed(directory: str, like: Any, index: int, epoch: int | None = None) -> Any:
  """Seed ``index`` of a checkpointed (seed-batched) state, on the host: :func:`to_host` leaves
  (numpy; a PRNG key as a :class:`HostKey`). The arrays of the step are read into host memory, not
  onto a device, and only the seed's slice is kept (``like``: as for :func:`restore`)."""
  epoch = latest_epoch(directory) if epoch is None else epoch
  if epoch is None:
    raise CheckpointError(f"no complete checkpoint in {directory}")
  leaves, treedef = jax.tree.flatten(like)
  is_key = [jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) for x in leaves]
  targets = [jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=jax.sharding.SingleDeviceSharding(jax.local_devices()[0]))
             if k else np.empty(x.shape, x.dtype) for x, k in zip(leaves, is_key)]
  stored = _read_state(directory, epoch, _stored_leaves(targets))
  out = []
  for i, (x, k) in enumerate(zip(leaves, is_key)):
    a = stored.pop(str(i), None)
    if a is None:
      a = np.zeros(x.shape[1:], x.dtype) if not k else None
      out.append(a)
    else:
      out.append(to_host(a[index]) if k else np.array(np.asarray(a)[index]))
  return jax.tree.unflatten(treedef, out)
