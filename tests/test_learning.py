"""Learning evidence without a GPU: LAMPS and MBPO solve ``inverted_pendulum`` on a 2-core CPU.

Three seeds run vmapped through the library's own runner (``lazyrl.run.runner.make_init`` /
``make_epoch``, i.e. ``lamps_step_seeds``) on the inverted_pendulum preset (docs/small_tasks.md),
scaled down so that the whole file runs in minutes on a CPU (:data:`SMALL`: 2000 real steps in
250-step epochs, SAC 2 x 64 with 10 updates per real step, a 5-member 3 x 64 ensemble, 5000
rollouts per fit). ν is the shipped expert's dataset (``inverted_pendulum:2000``, 1000 rows of ν
after the 1000 that go into the model buffer). Every epoch ends with one mean-action evaluation
episode per seed (1000 steps, the return is the number of steps the pole stays up).

The statistic is the mean over seeds of the best evaluation return each seed reached within the
run's real steps (:func:`best_mean`); a run stops at the first epoch that reaches its threshold
(the statistic never decreases, so the verdict is the full run's). Measured on a 2-core CPU (eval
returns of seeds 0, 1, 2):

* LAMPS must reach :data:`LAMPS_THRESHOLD` (900 of 1000). Measured: 1000 (every seed 1000 by 1000
  real steps: seeds 0 and 1 after 750, seed 2 after 1000; all three at 1000 after 1250 and 2000;
  15, 3, 3 after the first epoch).
* MBPO (no ν, 250 random initial steps) must reach :data:`MBPO_THRESHOLD` (50). Measured: 69.3
  (bests 65, 57, 86 at 1500-2000 steps, rising from 4-34 in the first four epochs): without ν it
  learns far more slowly (mbrl-lib's MBPO runs 20000 steps on this task).
* The control, LAMPS with ``sac_update_actor=False`` (critics, α and model train, the actor keeps
  its initial parameters), must stay below :data:`MBPO_THRESHOLD` and so below both thresholds:
  a pass is the actor's learning, not the evaluation or the env. Its policy is the same at every
  epoch, so it runs two epochs. Measured: 20.0 (bests 27, 20, 13).

With the disadvantage loss's sign flipped (``lazyrl.engine.disadvantage``, a copy of the package
on ``PYTHONPATH``) ``test_lamps_learns`` fails: measured 5.3, every seed at 3-7 in every epoch.
The whole file: 195-485 s in the full suite on a 2-core CPU, cold compilation cache, as the host's
load varies (docs/small_tasks.md, "The learning test").
"""
from __future__ import annotations

import functools
import json
import os

import jax
import numpy as np

import lazyrl
from lazyrl.run import runner

ENV = "inverted_pendulum"
SEEDS = (0, 1, 2)
SMALL = dict(num_steps=2000, epoch_length=250, num_eval_episodes=1, initial_exploration_steps=250,
             expert_size=1000, exploration_to_model_buffer=1000, ensemble_size=5, num_elites=4,
             model_hidden_size=64, model_num_layers=3, num_epochs_train_model=10,
             freq_train_model=250, effective_model_rollouts_per_step=20, sac_hidden_size=64,
             num_sac_updates_per_step=10, sac_batch_size=128, pdam_diagnostics=False)
LAMPS_THRESHOLD = 900.0
MBPO_THRESHOLD = 50.0


@functools.lru_cache(maxsize=None)
def curve(algo: str, epochs: int | None = None, stop_at: float | None = None, **overrides) -> np.ndarray:
  """Evaluation returns, shape ``(epochs run, seeds)``, of ``algo`` with :data:`SMALL`.

  With ``stop_at`` the run ends after the first epoch at which :func:`best_mean` reaches it: the
  statistic never decreases, so a test of ``best_mean >= stop_at`` over the whole run passes or
  fails exactly as over these epochs. ``LAZYRL_LEARNING_LOG`` (a path: one JSON line per run, the
  curve measured) always runs every epoch."""
  config = lazyrl.make_config(ENV, algo, **(SMALL | overrides))
  exploration = lazyrl.load_exploration(f"{ENV}:2000") if config.uses_exploration else None
  states = runner.make_init(config)(runner.seed_keys(SEEDS), exploration)
  epoch = runner.make_epoch(config)
  log = os.environ.get("LAZYRL_LEARNING_LOG")
  returns = []
  for _ in range(config.num_epochs if epochs is None else epochs):
    states, metrics = epoch(states)
    returns.append(np.asarray(jax.device_get(metrics["eval_return"])))
    if stop_at is not None and not log and best_mean(np.stack(returns)) >= stop_at:
      break
  out = np.stack(returns)
  if log:
    with open(log, "a") as f:
      f.write(json.dumps({"algo": algo, "overrides": overrides, "returns": out.round(1).tolist()}) + "\n")
  return out


def best_mean(returns: np.ndarray) -> float:
  """Mean over seeds of each seed's best evaluation return."""
  return float(returns.max(axis=0).mean())


def test_lamps_learns():
  returns = curve("lamps", stop_at=LAMPS_THRESHOLD)
  assert best_mean(returns) >= LAMPS_THRESHOLD, returns


def test_lamps_without_actor_updates_does_not_learn():
  returns = curve("lamps", epochs=2, sac_update_actor=False)
  assert best_mean(returns) < MBPO_THRESHOLD < LAMPS_THRESHOLD, returns


def test_mbpo_learns():
  returns = curve("mbpo", stop_at=MBPO_THRESHOLD)
  assert best_mean(returns) >= MBPO_THRESHOLD, returns
