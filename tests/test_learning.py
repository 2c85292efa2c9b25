"""Learning evidence without a GPU: LAMPS, MBPO-SysID and MBPO learn ``inverted_pendulum`` on a 2-core CPU.

Three seeds of each algorithm run vmapped through the library's own programs
(``lazyrl.run.programs.init_seeds`` / ``epoch_seeds``, i.e. ``lamps_step_seeds``) on the
inverted_pendulum preset (docs/small_tasks.md), scaled down so that the file runs in minutes on a
CPU (:data:`SMALL`: 250-step epochs, SAC 2 x 64 with 10 updates per real step at learning rate
1e-3 and batch 64, a 5-member 3 x 64 ensemble fitted for up to 40 model epochs (patience 5), 5000
rollouts per fit). ν is the shipped expert's dataset (``inverted_pendulum:2000``: its first 1000
rows also go into the model data D); MBPO uses none and starts from 250 random steps. Every epoch
ends with one mean-action evaluation episode per seed (1000 steps; the return is the number of
steps the pole stays up).

**The statistic** (:func:`late_mean`) is the mean of the evaluation returns over the seeds and the
last :data:`LAST` epochs of a run of fixed length (:data:`EPOCHS`), so a run that reaches 1000 once
and falls back does not pass. This task's returns are nearly bimodal (a policy balances for all
1000 steps or drops the pole within ~250), so one seed relapsing for an epoch costs a learned run
a few hundred points: the threshold (:data:`THRESHOLD`, 300 for each algorithm) sits well below
every learned run on its seeds 0-2 and about nine times above every control. Measured on a 2-core
CPU (docs/small_tasks.md, "The learning test", has the curves and the numbers before the batched
twin critics, which draw the critics' initial parameters differently):

=============  ======  ==========  =============  ===================================
algorithm      epochs  seeds 0-2   seeds 3-5      with its actor off / its model off
=============  ======  ==========  =============  ===================================
LAMPS          10      1000.0      834.4          23.8 / 17.2
MBPO-SysID     12      779.6       782.5          25.9 / 12.1
MBPO           14      679.3       277.6 (fails)  23.4 / 14.2
=============  ======  ==========  =============  ===================================

**Controls.** ``test_untrained_actor_stays_far_below_the_thresholds`` evaluates LAMPS's initial
actor (:data:`UNTRAINED_EPISODES` episodes a seed; measured 27.8, and 19.4 on seeds 3-5), which
must stay below :data:`CONTROL_CEILING` (a fifth of the threshold). ``LAZYRL_LEARNING_CONTROLS=1``
adds, for each algorithm, its full-length run with the actor off (``sac_update_actor=False``:
critics, α and the model train, the actor keeps its initial parameters) and with the model off
(``model_lr=1e-12``: the ensemble keeps its initial random parameters, so SAC learns from the
rollouts of a model that knows nothing of the env); each must fail its algorithm's threshold
(the table's last column; all six fail). With the disadvantage loss's sign flipped
(``lazyrl.engine.disadvantage.make_disadvantage_actor_loss`` monkeypatched in a fresh process)
LAMPS's statistic is 48.4, so ``test_learns[lamps]`` fails.

**Time.** The runs start together in threads (the file runs on one pytest worker, and a compiled
epoch runs without the GIL), and their epochs compile at XLA's backend optimisation level 1
(:data:`COMPILER_OPTIONS`) rather than the suite's 0 (``tests/xla_flags.py``): these runs spend
more time in their epochs than in their compiles. Alone on the 2-core CPU with an empty
compilation cache the file took 3.2 minutes (each run 79-103 s to start and 75-90 s for its
epochs). ``LAZYRL_LEARNING_SEEDS`` (e.g. ``3,4,5``)
picks other seeds, and ``LAZYRL_LEARNING_LOG`` (a path) appends one JSON line per run with its
per-epoch returns and times.
"""
from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import os
import time

import jax
import numpy as np
import pytest

import lazyrl
from lazyrl.run import programs

ENV = "inverted_pendulum"
SEEDS = tuple(int(s) for s in os.environ.get("LAZYRL_LEARNING_SEEDS", "0,1,2").split(","))
SMALL = dict(epoch_length=250, num_eval_episodes=1, initial_exploration_steps=250, expert_size=1000,
             exploration_to_model_buffer=1000, ensemble_size=5, num_elites=4, model_hidden_size=64,
             model_num_layers=3, num_epochs_train_model=40, freq_train_model=250,
             effective_model_rollouts_per_step=20, sac_hidden_size=64, num_sac_updates_per_step=10,
             sac_batch_size=64, sac_lr=1e-3, pdam_diagnostics=False)
ALGOS = ("lamps", "mbpo-sysid", "mbpo")
EPOCHS = {"lamps": 10, "mbpo-sysid": 12, "mbpo": 14}  # each run's fixed length
LAST = 4                                              # the statistic's epochs
THRESHOLD = {algo: 300.0 for algo in ALGOS}
UNTRAINED_EPISODES = 4                                # per seed
CONTROL_CEILING = min(THRESHOLD.values()) / 5
# What the opt-in controls break: the actor (kept at its initial parameters) or the model (kept,
# to within 1e-8, at its initial random parameters: model_lr must be > 0).
BROKEN = {"actor off": dict(sac_update_actor=False), "model off": dict(model_lr=1e-12)}
CONTROLS = os.environ.get("LAZYRL_LEARNING_CONTROLS") == "1"
# The runs' epochs compile at XLA's backend optimisation level 1, not the suite's 0 (tests/xla_flags.py).
COMPILER_OPTIONS = {"xla_backend_optimization_level": 1}


@dataclasses.dataclass(frozen=True)
class Run:
  """One run of the file: ``algo`` with :data:`SMALL` and ``overrides`` for ``epochs`` epochs;
  with ``untrained`` it also evaluates its initial actor first."""

  algo: str
  epochs: int
  overrides: tuple = ()
  untrained: bool = False


RUNS = {algo: Run(algo, EPOCHS[algo], untrained=algo == "lamps") for algo in ALGOS}
CONTROL_RUNS = {f"{algo}, {what}": Run(algo, EPOCHS[algo], tuple(overrides.items()))
                for algo in ALGOS for what, overrides in BROKEN.items()}
RUNS.update(CONTROL_RUNS)


def train(run: Run) -> dict[str, np.ndarray]:
  """``returns``: the evaluation returns, shape ``(epochs, seeds)``; with ``run.untrained`` also
  ``untrained``: the initial actor's returns, shape ``(seeds, UNTRAINED_EPISODES)``."""
  overrides = SMALL | dict(run.overrides)
  config = lazyrl.make_config(ENV, run.algo, num_steps=run.epochs * SMALL["epoch_length"], **overrides)
  exploration = lazyrl.load_exploration(f"{ENV}:2000") if config.uses_exploration else None
  t0 = time.perf_counter()
  states = programs.init_seeds(config, programs.seed_keys(SEEDS), exploration)
  out = {}
  if run.untrained:
    evaluate = jax.jit(jax.vmap(lazyrl.evaluate, in_axes=(None, 0, 0, None)), static_argnums=(0, 3))
    keys = jax.random.split(jax.random.key(1), len(SEEDS))
    out["untrained"] = np.asarray(evaluate(config, states, keys, UNTRAINED_EPISODES)["returns"])
  epoch = programs.epoch_seeds.lower(config, states).compile(compiler_options=COMPILER_OPTIONS)
  t1 = time.perf_counter()
  returns = []
  for _ in range(run.epochs):
    states, metrics = epoch(states)
    returns.append(np.asarray(jax.device_get(metrics["eval_return"])))
  out["returns"] = np.stack(returns)
  log = os.environ.get("LAZYRL_LEARNING_LOG")
  if log:
    with open(log, "a") as f:
      f.write(json.dumps({"algo": run.algo, "epochs": run.epochs, "overrides": dict(run.overrides),
                          "seeds": SEEDS, "start_s": round(t1 - t0, 1),  # init, compile (and the untrained evaluation)
                          "epochs_s": round(time.perf_counter() - t1, 1),
                          **{k: v.round(1).tolist() for k, v in out.items()}}) + "\n")
  return out


def late_mean(returns: np.ndarray) -> float:
  """Mean over the seeds and the last :data:`LAST` epochs."""
  return float(returns[-LAST:].mean())


@pytest.fixture(scope="module")
def runs(request):
  """The futures of the runs that this pytest run's selected tests of the file use, all started at once (in
  threads: the file runs on one pytest worker, and a compiled epoch runs without the GIL)."""
  names = {item.callspec.params["run"] for item in request.session.items
           if getattr(item, "module", None) is request.module}
  names = sorted(n for n in names if CONTROLS or n not in CONTROL_RUNS)
  names.sort(key=lambda n: -RUNS[n].epochs)  # the longest first
  with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, len(names))) as pool:
    yield {name: pool.submit(train, RUNS[name]) for name in names}


@pytest.mark.parametrize("run", ALGOS)
def test_learns(run, runs):
  returns = runs[run].result()["returns"]
  assert late_mean(returns) >= THRESHOLD[run], returns


@pytest.mark.parametrize("run", ["lamps"])
def test_untrained_actor_stays_far_below_the_thresholds(run, runs):
  untrained = runs[run].result()["untrained"]
  assert untrained.mean() < CONTROL_CEILING, untrained


@pytest.mark.skipif(not CONTROLS, reason="full-length controls: LAZYRL_LEARNING_CONTROLS=1")
@pytest.mark.parametrize("run", list(CONTROL_RUNS))
def test_broken_algorithm_fails(run, runs):
  returns = runs[run].result()["returns"]
  assert late_mean(returns) < THRESHOLD[RUNS[run].algo], returns
