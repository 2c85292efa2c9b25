"""lamps_step: its counts on hopper (a contact env whose episodes end early); vmap over seeds = single
seeds, one trace, resume and every algorithm on pointmaze (the cheapest epoch to compile)."""
import os

import jax
import numpy as np
import pytest

import lazyrl
from lazyrl.run import launch, runner
from lazyrl.run import metrics_log as lzlog
from lazyrl.run.options import RunOptions
from lazyrl.engine import pdam

from engine_helpers import counting_traces, exploration, single_init, single_step, tiny_config

SEEDS = [0, 1, 2]


@pytest.fixture(scope="module")
def lamps_cfg():
  return tiny_config("hopper", "lamps")


def _epochs(config, states, n, fn):
  out = []
  for _ in range(n):
    states, m = fn(config, states)
    out.append(jax.device_get(m))
  return states, out


def test_vmap_over_seeds_equals_single_seed_calls():
  """Seed i of a vmapped run = a single-seed run of seed i, to float rounding.

  XLA sums batched MJX physics in another order than unbatched physics; contact dynamics
  (halfcheetah's feet) amplify those 1e-7 differences within an episode, so this runs on the
  point mass of pointmaze, whose free motion does not, and checks two epochs tightly.
  """
  cfg = tiny_config("pointmaze", "lamps", episode_length=15, epoch_length=20)
  ex = exploration("pointmaze")
  batched = runner.init_seeds(cfg, runner.seed_keys(SEEDS), ex)
  batched, bm = _epochs(cfg, batched, 2, runner.epoch_seeds)
  for i, seed in enumerate(SEEDS):
    single = single_init(cfg, jax.random.key(seed), ex)
    single, sm = _epochs(cfg, single, 2, single_step)
    for e in range(2):
      for k in ("eval_return", "critic_loss", "actor_loss", "model_loss", "model_val_score",
                "env_steps", "sac_updates", "sac_buffer_size", "entropy"):
        np.testing.assert_allclose(bm[e][k][i], sm[e][k], rtol=1e-3, atol=1e-4, err_msg=f"{k} seed {seed} epoch {e}")
    np.testing.assert_allclose(batched.real_data.data["obs"][i], single.real_data.data["obs"], rtol=1e-4, atol=1e-4)
    for x, y in zip(jax.tree.leaves(batched.sac.actor_params), jax.tree.leaves(single.sac.actor_params)):
      np.testing.assert_allclose(x[i], y, rtol=1e-3, atol=1e-4)
    np.testing.assert_array_equal(jax.random.key_data(batched.key[i]), jax.random.key_data(single.key))


def test_metrics_and_counts(lamps_cfg):
  """The counts of one epoch, on the one locomotion env that is compiled and run in the suite (the
  others are traced in test_envs.py): hopper, whose episodes end early, so resets happen mid-epoch."""
  ex = exploration("hopper")
  state = single_init(lamps_cfg, jax.random.key(5), ex)
  # docs/algorithm.md §1.5 setup: 10 initial exploration steps + 10 ν rows in D; 10 in the real data
  assert int(state.model_data.size) == 20 and int(state.real_data.size) == 10
  state, m = single_step(lamps_cfg, state)
  required = {"eval_return", "env_steps", "model_loss", "model_val_score", "critic_loss", "actor_loss",
              "alpha", "entropy", "rollout_length"} | set(pdam.METRICS)
  assert required <= set(m)
  assert all(np.isfinite(float(v)) for v in m.values())
  assert float(m["env_steps"]) == 20 and float(m["nonfinite"]) == 0 and float(m["sac_updates"]) > 0
  # per real step: 1 on-policy + 1 ν sample into D, 1 into the real data
  assert int(state.model_data.size) == 20 + 2 * 20 and int(state.real_data.size) == 10 + 20
  # fits every 5 steps (freq_train_model / 2): 4 rollout batches of 40, but the rollout buffer holds
  # rollout_length x batch x rollout_batches_retained_per_epoch (= ceil(20 / 10)) = 80, half an epoch
  # (docs/algorithm.md §1.5 note)
  assert lamps_cfg.fits_per_epoch == 4 and lamps_cfg.rollout_batches_retained_per_epoch == 2
  assert lamps_cfg.rollout_buffer_capacity(1) == 80 and float(m["sac_buffer_size"]) == 80
  assert float(m["sac_updates"]) == (20 - 4) * 2
  assert float(m["rollout_length"]) == 1.0
  state, m = single_step(lamps_cfg, state)
  assert float(m["rollout_length"]) == 2.0 and int(state.epoch) == 2


def test_epoch_is_traced_once():
  ex = exploration("pointmaze")
  cfg = tiny_config("pointmaze", "lamps", sac_tau=0.01)  # a config no other test compiles
  state = single_init(cfg, jax.random.key(0), ex)
  with counting_traces() as traces:
    for _ in range(4):  # the rollout length and rollout buffer capacity change across these epochs
      state, m = single_step(cfg, state)
  assert traces["lamps_step"] == 1, traces
  assert float(m["rollout_length"]) == 3.0


def test_resume_equals_uninterrupted_run(tmp_path):
  lamps_cfg, ex = tiny_config("pointmaze", "lamps"), exploration("pointmaze")

  def train(name, epochs, resume=False):
    out = str(tmp_path / name)
    plan = launch.resume_runs(out) if resume else launch.config_runs([lamps_cfg], SEEDS, out)
    launch.train(plan, ex, epochs, RunOptions(progress=False))
    return lzlog.read_csv(os.path.join(out, "metrics.csv"))

  full = train("full", 3)
  train("part", 2)
  resumed = train("part", 3, resume=True)
  drop = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
  assert drop(full) == drop(resumed)  # bitwise on CPU
  a = runner.final_state(lamps_cfg, SEEDS, ex, str(tmp_path / "full"))
  b = runner.final_state(lamps_cfg, SEEDS, ex, str(tmp_path / "part"))
  for x, y in zip(jax.tree.leaves(a.sac), jax.tree.leaves(b.sac)):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize("algo", ["mbpo", "mbpo-sysid", "mbpo-sysid-2x"])
def test_every_algorithm_runs_an_epoch(algo):
  cfg = tiny_config("pointmaze", algo)
  ex = exploration("pointmaze") if cfg.uses_exploration else None
  state = single_init(cfg, jax.random.key(0), ex)
  if algo == "mbpo":  # no exploration data at all; 10 initial steps only
    assert int(state.model_data.size) == 10 and state.nu["obs"].shape[0] == 0
  else:
    assert int(state.model_data.size) == 20
  state, m = single_step(cfg, state)
  assert all(np.isfinite(float(v)) for v in m.values()), m
  assert set(pdam.METRICS) <= set(m)  # PDAM terms for every algorithm
  mult = 2 if algo.startswith("mbpo-sysid") else 1
  assert float(m["env_steps"]) == 20 * mult
  per_step = cfg.num_sac_updates_per_step
  fits = cfg.train_interval
  assert float(m["sac_updates"]) == (20 - (fits - 1)) * per_step
  grown = 20 if algo == "mbpo" else 40
  assert int(state.model_data.size) == (10 if algo == "mbpo" else 20) + grown


def test_init_rejects_bad_exploration():
  cfg = tiny_config("halfcheetah", "lamps")
  with pytest.raises(lazyrl.ExplorationError, match="needs 50"):
    lazyrl.init(cfg, jax.random.key(0), exploration("halfcheetah", n=30))
  with pytest.raises(lazyrl.ExplorationError, match="needs an exploration dataset"):
    lazyrl.init(cfg, jax.random.key(0), None)
  with pytest.raises(lazyrl.ExplorationError, match="for env 'hopper'"):
    lazyrl.init(cfg, jax.random.key(0), exploration("hopper"))


def test_matmul_precision_reaches_every_matmul_of_the_epoch():
  """``matmul_precision`` sets the precision of every float32 dot the epoch and init trace
  (networks, gradients, model, evaluation); "default" leaves JAX's own (DEFAULT) in place."""
  import re
  ex = exploration("pointmaze")
  seen = {}
  for p, want in (("default", "DEFAULT"), ("float32", "HIGHEST")):
    cfg = tiny_config("pointmaze", "lamps", matmul_precision=p, pdam_diagnostics=True)
    state = jax.eval_shape(lambda k: lazyrl.init(cfg, k, ex), jax.random.key(0))
    for fn, args in ((lambda s: lazyrl.lamps_step(cfg, s), (state,)),
                     (lambda k: lazyrl.init(cfg, k, ex), (jax.random.key(0),))):
      text = jax.jit(fn).lower(*args).as_text()
      found = set(re.findall(r"dot_general[^\n]*precision = \[(\w+), \w+\]", text))
      n = len(re.findall(r"dot_general", text))
      assert n > 10 and found == {want}, (p, found, n)
      seen[p] = n
  assert seen["default"] == seen["float32"]  # same program, only the precision differs
