"""Tiny configs, synthetic exploration data and cached compiled programs shared by the tests."""
from __future__ import annotations

import collections
import contextlib
import csv
import functools
import json
import os

import jax
import numpy as np

import lazyrl
from lazyrl.datasets.format import from_arrays
from lazyrl.envs import registry

TINY = dict(num_steps=200, epoch_length=20, episode_length=15, freq_train_model=10,
            effective_model_rollouts_per_step=4, num_sac_updates_per_step=2, sac_hidden_size=32,
            model_hidden_size=32, ensemble_size=3, num_elites=2, expert_size=40,
            exploration_to_model_buffer=10, initial_exploration_steps=10, num_eval_episodes=2,
            sac_batch_size=16, model_batch_size=16, rollout_schedule=(1, 3, 1, 3),
            num_epochs_train_model=3, model_fit_unroll=1)
# model_fit_unroll=1: some tests compare runs of different programs bitwise (LAMPS-MM with
# mm_weight=0 against LAMPS, tests/test_lamps_mm.py), and XLA fuses an unrolled fit's steps by
# their context, so with the default unroll the two programs differ in the last bits (the actor
# loss by 8e-8 relative); test_model_fit.py tests the unrolled fit.


def tiny_config(env: str = "halfcheetah", algo: str = "lamps", **overrides) -> lazyrl.Config:
  return lazyrl.make_config(env, algo, **(TINY | overrides))


def random_arrays(env: str, n: int = 60, seed: int = 0) -> dict[str, np.ndarray]:
  spec = registry.get_env_spec(env)
  rng = np.random.default_rng(seed)
  return dict(observations=rng.normal(size=(n, spec.observation_size)),
              actions=rng.uniform(-1, 1, size=(n, spec.action_size)),
              next_observations=rng.normal(size=(n, spec.observation_size)),
              rewards=rng.normal(size=n), terminals=np.zeros(n, bool), timeouts=np.zeros(n, bool))


@functools.lru_cache(maxsize=None)
def exploration(env: str = "halfcheetah", n: int = 60) -> lazyrl.Exploration:
  return from_arrays(random_arrays(env, n), {"env": env, "source": "random-test"})


def exploration_file(directory, env: str) -> str:
  """A ``.npz`` of :func:`random_arrays` for ``env`` in ``directory``; its path."""
  p = os.path.join(directory, f"{env}.npz")
  lazyrl.save_exploration(p, random_arrays(env), {"env": env, "source": "test"})
  return p


def memory_maps() -> int:
  """Number of memory mappings of this process (0 where ``/proc`` has no maps file): XLA:CPU's
  compiled programs hold thousands each (``tests/conftest.py``, ``benchmarks/memory_maps.py``)."""
  try:
    with open("/proc/self/maps", "rb") as f:
      return sum(1 for _ in f)
  except OSError:
    return 0


single_init = jax.jit(lazyrl.init, static_argnums=0)
single_step = jax.jit(lazyrl.lamps_step, static_argnums=0)

# jax.monitoring's event of one jit trace (a top-level ``jax.jit`` tracing its function), recorded
# with the function's name whether the program is then compiled or found in a cache.
JIT_TRACE_EVENT = "/jax/core/compile/jaxpr_trace_duration"


@contextlib.contextmanager
def counting_traces():
  """Counts the jit traces made inside the block by function name (a ``collections.Counter``):
  a jitted ``lazyrl.lamps_step`` counts as ``"lamps_step"``, ``lamps_step_seeds`` as
  ``"lamps_step_seeds"``; jits nested in a traced function do not count."""
  counts = collections.Counter()

  def listen(event, duration, **kwargs):
    del duration
    if event == JIT_TRACE_EVENT:
      counts[kwargs.get("fun_name")] += 1

  jax.monitoring.register_event_duration_secs_listener(listen)
  try:
    yield counts
  finally:
    jax.monitoring.unregister_event_duration_listener(listen)


def assert_epoch_traces(env: str, algo: str = "lamps", **overrides) -> dict:
  """Traces (``jax.eval_shape``: no compile) init and one ``lamps_step`` of ``env``'s tiny config and
  checks what an epoch keeps: the state's structure, shapes and dtypes, and scalar float metrics
  (the common ones for every env, ``success_rate`` where the env reports it).
  Returns the metrics' shapes."""
  cfg = tiny_config(env, algo, **overrides)
  ex = exploration(env)  # made outside the trace (it is cached)
  state = jax.eval_shape(lambda k: lazyrl.init(cfg, k, ex), jax.random.key(0))
  after, metrics = jax.eval_shape(lambda s: lazyrl.lamps_step(cfg, s), state)
  assert jax.tree.structure(after) == jax.tree.structure(state)
  assert [(x.shape, x.dtype) for x in jax.tree.leaves(after)] == [(x.shape, x.dtype) for x in jax.tree.leaves(state)]
  assert all(m.shape == () and jax.numpy.issubdtype(m.dtype, jax.numpy.floating) for m in metrics.values()), metrics
  for k in ("env_steps", "sac_updates", "eval_return", "critic_loss", "actor_loss", "model_loss"):
    assert k in metrics, k
  assert ("success_rate" in metrics) == registry.get_env_spec(env).reports_success
  return metrics


def set_args(values: dict) -> list[str]:
  """``--set KEY=VALUE`` flags for ``values`` (tuples as JSON lists)."""
  out = []
  for k, v in values.items():
    out += ["--set", f"{k}={json.dumps(list(v) if isinstance(v, tuple) else v)}"]
  return out


def csv_cells(path) -> list[dict[str, str]]:
  """metrics.csv as text cells, without the wall-clock column."""
  with open(path, newline="") as f:
    return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(f)]


def run_main(main, argv, capsys) -> tuple[int, list[str]]:
  """(exit code, stderr lines) of a script's ``main(argv)``, whether it returns or exits."""
  try:
    code = main(argv)
  except SystemExit as e:
    code = e.code
  return code, capsys.readouterr().err.strip().splitlines()
