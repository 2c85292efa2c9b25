"""Run configuration: one frozen, hashable dataclass with the paper's per-env presets (docs/algorithm.md §1.2).

``make_config(env, algo, **overrides)`` is the only way users should build a :class:`Config`; it
applies the presets of docs/algorithm.md §1.2 (the ``L`` / ``S`` / ``M`` columns) and validates every value.
Field names are the original code's hyperparameter names. A ``Config`` is passed to jitted functions as a
static argument, so changing any field means one new compilation, and equal configs share one.

Paper vs public code (docs/algorithm.md §1.2, Part 5), each behind a named field:

* ``sysid_preset``: ``"paper"`` (default, the paper's Appendix: MBPO-SysID uses 400 rollouts / 20
  updates per step, hopper 400 / 40; the 2x variant doubles both) or ``"repo"`` (the checked-in
  ``sysid_<env>.yaml`` values: cheetah 800/20, hopper 800/30, walker 800/30, ant 400/20,
  humanoid 1000/40, maze 400/20). LAMPS always uses its checked-in ``lambs_<env>.yaml`` values.
* ``actor_state_source`` (docs/algorithm.md §1.5 step 5): where LAMPS's disadvantage actor update takes its
  states. ``"mixture"`` (default, the code): ν with probability ``policy_exp_ratio``, else the
  learner's own real transitions, the policy buffer (all MuJoCo configs have ratio 0, so: the
  policy buffer; pointmaze 0.5). ``"exploration"``: always ν (the paper's description).
  ``"policy_buffer"``: never ν.
* ``algo="lamps-mm"`` (experimental, beyond the paper's deep experiments): LAMPS whose model loss
  adds ``mm_weight`` x the value-moment loss of paper Alg. 4 over the value functions of the last
  ``mm_num_values`` epochs (``lazyrl.engine.mm``); LAMPS's presets. ``pdam_*`` fields control
  the PDAM diagnostics (paper Lemma 4.1, ``lazyrl.engine.pdam``) logged for every algorithm.
* ``model_train_interval``: env steps between model fits. ``None`` = the code's cadence:
  ``freq_train_model // 2`` for LAMPS / MBPO-SysID (8 fits per 1000-step epoch), ``freq_train_model``
  for MBPO (docs/algorithm.md §1.5 step 4, §1.6).

``actor_loss`` names SAC's actor loss (docs/algorithm.md §1.4): ``"disadvantage"`` (LAMPS and
LAMPS-MM) or ``"sac"`` (the standard loss: the MBPO family, or LAMPS's as the original code's
``policy_exp_ratio > 1`` selected it). :func:`config_from_dict` reads a run record written before
the field existed as that record trained: ``"sac"`` for the MBPO family and for a LAMPS record
with ``policy_exp_ratio > 1`` (whose ratio, unused by that loss, reads as 0), else
``"disadvantage"``.
"""
from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any, Optional

import numpy as np

from lazyrl.envs import registry
from lazyrl.util.jax_utils import MATMUL_PRECISIONS
from lazyrl.errors import LazyRLError

ALGOS = ("lamps", "mbpo", "mbpo-sysid", "mbpo-sysid-2x", "lamps-mm")
SAC_POLICIES = ("gaussian", "deterministic")
ACTOR_STATE_SOURCES = ("mixture", "exploration", "policy_buffer")
ACTOR_LOSSES = ("disadvantage", "sac")  # LAMPS's disadvantage loss, the standard SAC loss (docs/algorithm.md §1.4)
MM_VALUE_SAMPLINGS = ("all", "one")  # LAMPS-MM: value functions evaluated per model minibatch
SYSID_PRESETS = ("paper", "repo")
# What ``check_finite`` watches inside the compiled epoch; bit i of the ``nonfinite`` metric is
# quantity i (lazyrl.engine.numerics.fault_names decodes it).
NONFINITE_QUANTITIES = ("model_loss", "model_params", "model_predictions", "sac_loss", "actor_params",
                        "critic_params", "eval_return")


def rollout_length_at(schedule: tuple[int, int, int, int], epoch, xp=np):
  """The rollout length of an epoch (0-based) as int32: docs/algorithm.md §1.2's
  ``int(truncated_linear(min_epoch, max_epoch, min_len, max_len, epoch + 1))``, i.e.
  ``int(min_len + min(1, (x - min_epoch)/(max_epoch - min_epoch))·(max_len - min_len))`` for
  ``x = epoch + 1 > min_epoch`` (else ``min_len``), in exact integer arithmetic.

  The one formula of the schedule: ``xp=numpy`` on the host (:meth:`Config.rollout_length`, static
  buffer shapes), ``xp=jax.numpy`` on a traced epoch (:func:`lazyrl.engine.rollouts.rollout_length`).
  ``epoch`` may be an array of epochs.
  """
  lo_e, hi_e, lo_l, hi_l = schedule
  x = xp.asarray(epoch, xp.int32) + 1
  grown = lo_l + (xp.minimum(x - lo_e, hi_e - lo_e) * (hi_l - lo_l)) // (hi_e - lo_e)
  return xp.where(x <= lo_e, lo_l, grown).astype(xp.int32)


@dataclasses.dataclass(frozen=True)
class Config:
  """Every hyperparameter of one run (docs/algorithm.md §1.2-1.6). Build it with :func:`make_config`."""

  env: str
  algo: str = "lamps"
  backend: str = "mjx"
  mjx_solver: str = "brax"              # "brax": each env's own MJX solver; "fast": ant's (registry.MJX_SOLVERS)
  matmul_precision: str = "default"     # float32 matmuls: JAX's default (TF32 on recent GPUs) or one of jax_utils.MATMUL_PRECISIONS (bfloat16: bf16 operands, f32 sums)
  sysid_preset: str = "paper"

  # Run length and the real environment.
  num_steps: int = 150_000              # real env steps of the whole run (model_data's and real_data's capacity too)
  epoch_length: int = 1000              # real env steps per lamps_step call
  episode_length: int = 1000            # time limit of the real env (truncation, not termination)
  num_eval_episodes: int = 5            # mean-action episodes at the end of each epoch

  # Exploration data ν and initial data.
  expert_size: int = 10_000             # ν rows beyond the first ``exploration_to_model_buffer``
  exploration_to_model_buffer: int = 1000  # first ν rows also put into the model's training data D
  exploration_includes_initial: bool = True  # |ν| = expert_size + exploration_to_model_buffer (maze: expert_size)
  initial_exploration_steps: int = 1000  # untrained learner, sampled actions, before epoch 0
  model_exp_ratio: float = 0.0          # P(rollout starts from ν) per model fit
  policy_exp_ratio: float = 0.0         # disadvantage loss, mixture source: P(actor batch from ν)
  actor_state_source: str = "mixture"   # where the disadvantage loss takes its states (ACTOR_STATE_SOURCES)

  # Dynamics-model ensemble (docs/algorithm.md §1.3).
  ensemble_size: int = 7
  num_elites: int = 5
  model_hidden_size: int = 200
  model_num_layers: int = 4             # hidden layers
  model_lr: float = 1e-3
  model_wd: float = 1e-5                # coupled L2 (torch Adam weight_decay)
  model_batch_size: int = 256
  validation_ratio: float = 0.2
  patience: int = 5                     # model-fit epochs without 1% improvement before stopping
  improvement_threshold: float = 0.01
  num_epochs_train_model: Optional[int] = None  # cap on model-fit epochs per call; None = patience only
  model_score_chunk: int = 4096         # holdout score in chunks of this many rows, over filled slots only; 0 = all slots at once
  model_fit_unroll: int = 4             # minibatches per trip of the fit's loop (speed only: the same steps in the same order)
  model_min_logvar: float = -10.0
  model_max_logvar: float = 0.5

  # Model training cadence and branched rollouts (docs/algorithm.md §1.5 step 4).
  freq_train_model: int = 250
  model_train_interval: Optional[int] = None
  effective_model_rollouts_per_step: int = 400
  rollout_schedule: tuple[int, int, int, int] = (20, 150, 1, 1)  # min_epoch, max_epoch, min_len, max_len
  num_epochs_to_retain_sac_buffer: int = 1

  # SAC (docs/algorithm.md §1.4).
  actor_loss: str = "disadvantage"      # ACTOR_LOSSES; "disadvantage" needs a LAMPS algo
  num_sac_updates_per_step: int = 20
  sac_updates_every_steps: int = 1
  real_data_ratio: float = 0.0          # P(an update's batch comes from D, not from the rollouts)
  sac_gamma: float = 0.99
  sac_tau: float = 0.005
  sac_alpha: float = 0.2
  sac_policy: str = "gaussian"
  sac_target_update_interval: int = 1
  sac_automatic_entropy_tuning: bool = True
  sac_target_entropy: Optional[float] = -1.0  # None = -|A|
  sac_scan_unroll: int = 1              # SAC updates per trip of a step's update loop (speed only; docs/running.md)
  sac_hidden_size: int = 512
  sac_lr: float = 3e-4
  sac_batch_size: int = 256
  # Control runs (tests/test_learning.py): False skips every actor step, so the actor keeps its
  # initial parameters while critics, α and the model train as usual. True: the algorithm.
  sac_update_actor: bool = True

  # Diagnostics.
  check_finite: bool = True             # flag NaN/inf in losses, parameters and predictions
  # Testing aid (never set in real runs): at epoch ``inject_nonfinite_epoch`` (0-based; -1 = off),
  # lamps_step makes ``inject_nonfinite_quantity`` (one of NONFINITE_QUANTITIES) NaN, in the seed at
  # index ``inject_nonfinite_seed`` of the vmapped batch (-1: every seed) (lazyrl.engine.faults
  # wraps the epoch's pieces; off, it adds nothing to the compiled epoch).
  inject_nonfinite_epoch: int = -1
  inject_nonfinite_quantity: str = "model_loss"
  inject_nonfinite_seed: int = -1
  # PDAM terms (paper Lemma 4.1, lazyrl.engine.pdam) estimated at every epoch end.
  pdam_diagnostics: bool = True
  pdam_batch_size: int = 1024           # rows of ν and of the learner's real data per estimate
  pdam_action_samples: int = 4          # sampled actions per V(s) (deterministic policy: its action)

  # LAMPS-MM (algo "lamps-mm", experimental): value-moment model loss of paper Alg. 4.
  mm_num_values: int = 5                # K: value functions of the last K epochs (FTRL aggregate)
  mm_weight: float = 1.0                # weight of the value-moment loss; 0 = LAMPS exactly
  mm_model_samples: int = 1             # reparameterised s'' draws per (row, member) inside |·|
  mm_value_sampling: str = "one"        # per minibatch: "one" filled V_k drawn uniformly, or "all" (exact mean)

  # ---- derived quantities -------------------------------------------------------------------
  @property
  def num_epochs(self) -> int:
    return math.ceil(self.num_steps / self.epoch_length)

  @property
  def is_lamps(self) -> bool:
    """LAMPS and LAMPS-MM share everything but the model loss."""
    return self.algo in ("lamps", "lamps-mm")

  @property
  def is_mm(self) -> bool:
    """LAMPS-MM (experimental): keeps the ring of past value functions (``lazyrl.engine.mm``)."""
    return self.algo == "lamps-mm"

  @property
  def uses_mm_loss(self) -> bool:
    """The value-moment loss is part of the model fit (LAMPS-MM with ``mm_weight > 0``)."""
    return self.is_mm and self.mm_weight > 0

  @property
  def is_sysid(self) -> bool:
    return self.algo in ("mbpo-sysid", "mbpo-sysid-2x")

  @property
  def uses_exploration(self) -> bool:
    """MBPO uses no exploration data at all (docs/algorithm.md §1.6)."""
    return self.algo != "mbpo"

  @property
  def nu_size(self) -> int:
    """Rows of the exploration dataset that form ν (docs/algorithm.md §1.5 step 4)."""
    if not self.uses_exploration:
      return 0
    return self.expert_size + (self.exploration_to_model_buffer if self.exploration_includes_initial else 0)

  @property
  def train_interval(self) -> int:
    if self.model_train_interval is not None:
      return self.model_train_interval
    return self.freq_train_model if self.algo == "mbpo" else max(1, self.freq_train_model // 2)

  @property
  def rollout_batch_size(self) -> int:
    return self.effective_model_rollouts_per_step * self.freq_train_model

  @property
  def rollout_batches_retained_per_epoch(self) -> int:
    """mbrl-lib's ``trains_per_epoch``, ``ceil(epoch_length / freq_train_model)``: the rollout
    batches the rollout buffer holds per retained epoch (:meth:`rollout_buffer_capacity`). Not
    the number of fits: LAMPS and MBPO-SysID fit every ``freq_train_model // 2`` steps, 8 times in
    a 1000-step epoch where this is 4 (:attr:`fits_per_epoch`)."""
    return math.ceil(self.epoch_length / self.freq_train_model)

  @property
  def fits_per_epoch(self) -> int:
    """Model fits (each followed by one rollout batch) in an epoch: ``epoch_length // train_interval``,
    exactly when the interval divides the epoch; otherwise an epoch fits this many times or once more."""
    return self.epoch_length // self.train_interval

  @property
  def deterministic_policy(self) -> bool:
    return self.sac_policy == "deterministic"

  @property
  def env_steps_multiplier(self) -> int:
    """MBPO-SysID logs 2 x env steps: it counts the copied ν sample as an interaction (docs/algorithm.md §1.6)."""
    return 2 if self.is_sysid else 1

  def rollout_length(self, epoch: int) -> int:
    """Host-side rollout length of an epoch (0-based): :func:`rollout_length_at` of the schedule."""
    return int(rollout_length_at(self.rollout_schedule, epoch))

  @property
  def max_rollout_length(self) -> int:
    return int(np.max(rollout_length_at(self.rollout_schedule, np.arange(self.num_epochs))))

  def rollout_buffer_capacity(self, rollout_length: int) -> int:
    """mbrl-lib's capacity of the rollout buffer (its SAC buffer) for a rollout length
    (docs/algorithm.md §1.5, epoch start): the rows of model rollouts kept
    (``TrainingState.rollouts``); an int, or int32 for a traced length."""
    return (rollout_length * self.rollout_batch_size * self.rollout_batches_retained_per_epoch
            * self.num_epochs_to_retain_sac_buffer)

  @property
  def max_rollout_buffer_capacity(self) -> int:
    """The rollout buffer's storage: its capacity at the longest rollout length of the run."""
    return self.rollout_buffer_capacity(self.max_rollout_length)

  @property
  def model_data_capacity(self) -> int:
    """Rows of the model's training data D (``TrainingState.model_data``), a FIFO ring: ``num_steps``."""
    return self.num_steps

  @property
  def target_entropy(self) -> float:
    if self.sac_target_entropy is None:
      return -float(registry.get_env_spec(self.env).action_size)
    return float(self.sac_target_entropy)

  def to_dict(self) -> dict[str, Any]:
    d = dataclasses.asdict(self)
    d["rollout_schedule"] = list(self.rollout_schedule)
    return d


# ---- presets (docs/algorithm.md §1.2) --------------------------------------------------------------------
# One row per env: ``"all"``, the values every algorithm shares, then one column per preset of
# docs/algorithm.md §1.2 with its run size (num_steps, effective_model_rollouts_per_step,
# num_sac_updates_per_step) and its own values: ``"lamps"`` (lambs_<env>.yaml; LAMPS and
# LAMPS-MM), ``"sysid-paper"`` (the paper's Appendix) and ``"sysid-repo"`` (sysid_<env>.yaml) for
# MBPO-SysID and its 2x variant (sysid_preset), ``"mbpo"`` (mbpo_<env>.yaml).


def _size(num_steps: int, rollouts: int, updates: int, **own: Any) -> dict[str, Any]:
  """One column of a row: its run size and its own values."""
  return dict(num_steps=num_steps, effective_model_rollouts_per_step=rollouts,
              num_sac_updates_per_step=updates, **own)


def _small_task(shared: dict[str, Any], num_steps: int, rollouts: int, updates: int) -> dict[str, dict]:
  """A small task's row (lazyrl.envs.small): one run size for every algorithm (mbrl-lib has no
  SysID config for them), MBPO with upstream mbrl-lib's algorithm/mbpo.yaml
  ``initial_exploration_steps`` of 5000, the value its mbpo_inv_pendulum / mbpo_pusher configs run
  with (the paper's fork raised it to 10000 for its deep tasks; on reacher's 15000 steps that would
  leave MBPO 5000 steps of its own)."""
  size = _size(num_steps, rollouts, updates)
  return {"all": shared, "lamps": dict(size, policy_exp_ratio=0.0), "sysid-paper": size,
          "sysid-repo": size, "mbpo": dict(size, initial_exploration_steps=5000)}


# The small tasks' shared values. inverted_pendulum and pusher: mbrl-lib 0.2.0's
# conf/overrides/mbpo_inv_pendulum.yaml / mbpo_pusher.yaml (model: its gaussian_mlp_ensemble,
# 7 x 4 x 200, our defaults), changed only where marked. inverted_double_pendulum and reacher have
# no mbrl-lib MBPO config: they take the values of their closest relative, as marked.
# inverted_pendulum: the yaml's fixed α = 0.3 without entropy tuning (its target entropy unused).
_PENDULUM = dict(patience=5, model_lr=1e-3, model_wd=5e-5, rollout_schedule=(1, 15, 1, 1),
                 sac_target_update_interval=1, sac_automatic_entropy_tuning=False, sac_alpha=0.3,
                 sac_target_entropy=-1.0, sac_hidden_size=256, sac_lr=3e-4, epoch_length=250,
                 episode_length=1000)
_MANIPULATOR = dict(patience=5, model_lr=1e-3, model_wd=5e-5, rollout_schedule=(1, 15, 1, 1),
                    sac_target_update_interval=4, sac_automatic_entropy_tuning=True,
                    sac_target_entropy=-0.05, sac_hidden_size=256, sac_lr=3e-4)

_ROWS = {
    "halfcheetah": {
        "all": dict(patience=5, model_lr=1e-3, model_wd=1e-5, rollout_schedule=(20, 150, 1, 1),
                    sac_target_update_interval=1, sac_automatic_entropy_tuning=True,
                    sac_target_entropy=-1.0, sac_hidden_size=512, sac_lr=3e-4),
        "lamps": _size(150_000, 400, 20, policy_exp_ratio=0.0), "sysid-paper": _size(150_000, 400, 20),
        "sysid-repo": _size(150_000, 800, 20), "mbpo": _size(400_000, 400, 10)},
    "hopper": {
        "all": dict(patience=5, model_lr=1e-3, model_wd=1e-5, rollout_schedule=(20, 150, 1, 15),
                    sac_target_update_interval=4, sac_automatic_entropy_tuning=False,
                    sac_target_entropy=1.0, sac_hidden_size=512, sac_lr=3e-4),
        "lamps": _size(150_000, 100, 20, policy_exp_ratio=0.0), "sysid-paper": _size(150_000, 400, 40),
        "sysid-repo": _size(150_000, 800, 30), "mbpo": _size(125_000, 400, 40)},
    "walker2d": {
        "all": dict(patience=10, model_lr=1e-3, model_wd=1e-5, rollout_schedule=(20, 150, 1, 1),
                    sac_target_update_interval=4, sac_automatic_entropy_tuning=False,
                    sac_target_entropy=-1.0, sac_hidden_size=1024, sac_lr=1e-4),
        "lamps": _size(150_000, 400, 20, policy_exp_ratio=0.0), "sysid-paper": _size(150_000, 400, 20),
        "sysid-repo": _size(150_000, 800, 30), "mbpo": _size(300_000, 400, 20)},
    "ant": {
        "all": dict(patience=10, model_lr=3e-4, model_wd=5e-5, rollout_schedule=(20, 100, 1, 25),
                    sac_target_update_interval=4, sac_automatic_entropy_tuning=False,
                    sac_target_entropy=-1.0, sac_hidden_size=1024, sac_lr=1e-4),
        "lamps": _size(150_000, 400, 20, policy_exp_ratio=0.0), "sysid-paper": _size(150_000, 400, 20),
        "sysid-repo": _size(150_000, 400, 20), "mbpo": _size(300_000, 400, 20)},
    "humanoid": {
        "all": dict(patience=10, model_lr=3e-4, model_wd=5e-5, rollout_schedule=(20, 300, 1, 25),
                    sac_target_update_interval=4, sac_automatic_entropy_tuning=False,
                    sac_target_entropy=-1.0, sac_hidden_size=1024, sac_lr=1e-4,
                    expert_size=50_000, num_epochs_to_retain_sac_buffer=5),
        "lamps": _size(150_000, 400, 20, policy_exp_ratio=0.0), "sysid-paper": _size(150_000, 400, 20),
        "sysid-repo": _size(150_000, 1000, 40), "mbpo": _size(300_000, 400, 20)},
    # MBPO on pointmaze uses the Gaussian policy and its own SAC values (docs/algorithm.md §1.2, M column).
    "pointmaze": {
        "all": dict(patience=5, model_lr=1e-3, model_wd=5e-5, rollout_schedule=(1, 15, 1, 1),
                    sac_target_update_interval=4, sac_automatic_entropy_tuning=True,
                    sac_target_entropy=-0.05, sac_hidden_size=512, sac_lr=3e-4,
                    epoch_length=800, episode_length=800, exploration_includes_initial=False,
                    sac_policy="deterministic"),
        "lamps": _size(200_000, 400, 20, policy_exp_ratio=0.5), "sysid-paper": _size(100_000, 400, 20),
        "sysid-repo": _size(100_000, 400, 20),
        "mbpo": _size(400_000, 400, 10, model_wd=1e-5, rollout_schedule=(20, 150, 1, 1),
                      sac_target_update_interval=1, sac_target_entropy=-1.0, sac_policy="gaussian")},
    # Small tasks: mbrl-lib's MBPO steps / rollouts / updates (inverted_pendulum 20000/400/10,
    # pusher 20000/400/20); double pendulum as pendulum, reacher 15000 (mbrl-lib's pets_reacher
    # num_steps) with pusher's 400/20.
    "inverted_pendulum": _small_task(_PENDULUM, 20_000, 400, 10),
    # As inverted_pendulum (same cart-pole family, 1000-step episodes, a termination rule).
    "inverted_double_pendulum": _small_task(_PENDULUM, 20_000, 400, 10),
    # pusher: epoch_length 100 (mbrl-lib: 150 = its trial_length on its own pets_pusher env): one
    # epoch is one episode of gym's Pusher (100 steps, which Brax's pusher follows).
    "pusher": _small_task(dict(_MANIPULATOR, epoch_length=100, episode_length=100), 20_000, 400, 20),
    # reacher: as pusher (manipulator, no termination); one epoch = one gym Reacher episode (50).
    "reacher": _small_task(dict(_MANIPULATOR, epoch_length=50, episode_length=50), 15_000, 400, 20),
}
# Algorithm-level values (conf/algorithm/*.yaml) and each algorithm's actor loss (docs/algorithm.md §1.6).
_ALGO = {
    "lamps": dict(num_eval_episodes=5, initial_exploration_steps=1000, actor_loss="disadvantage"),
    "lamps-mm": dict(num_eval_episodes=5, initial_exploration_steps=1000, actor_loss="disadvantage"),
    "mbpo-sysid": dict(num_eval_episodes=1, initial_exploration_steps=1000, actor_loss="sac"),
    "mbpo-sysid-2x": dict(num_eval_episodes=1, initial_exploration_steps=1000, actor_loss="sac"),
    "mbpo": dict(num_eval_episodes=1, initial_exploration_steps=10_000, actor_loss="sac"),
}


def _column(algo: str, sysid_preset: str) -> str:
  if algo in ("lamps", "lamps-mm"):  # LAMPS-MM: LAMPS's presets (experimental, no paper values)
    return "lamps"
  return "mbpo" if algo == "mbpo" else f"sysid-{sysid_preset}"


# PRESETS[(env, algo, sysid_preset)]: the field values of docs/algorithm.md §1.2 before user
# overrides; ``sysid_preset`` selects the MBPO-SysIDs' column and leaves the other algorithms'
# values alone. MBPO-SysID 2x's entries hold MBPO-SysID's counts: make_config doubles them after
# the overrides (_DOUBLED_BY_2X).
PRESETS: dict[tuple[str, str, str], dict[str, Any]] = {
    (env, algo, sp): {**row["all"], **_ALGO[algo], **row[_column(algo, sp)]}
    for env, row in _ROWS.items() for algo in ALGOS for sp in SYSID_PRESETS}
# The counts MBPO-SysID (2x) doubles (docs/algorithm.md §1.6), in the presets and in overrides.
_DOUBLED_BY_2X = ("effective_model_rollouts_per_step", "num_sac_updates_per_step")


def preset(env: str, algo: str = "lamps", sysid_preset: str = "paper") -> dict[str, Any]:
  """A copy of ``PRESETS[(env, algo, sysid_preset)]``, the docs/algorithm.md §1.2 field values
  before user overrides (for ``mbpo-sysid-2x`` MBPO-SysID's; :func:`make_config` doubles
  :data:`_DOUBLED_BY_2X` after them)."""
  if env not in _ROWS:
    raise LazyRLError(f"no hyperparameter preset for env {env!r}; valid choices: {', '.join(_ROWS)}")
  if algo not in ALGOS:
    raise LazyRLError(f"unknown algo {algo!r}; valid choices: {', '.join(ALGOS)}")
  if sysid_preset not in SYSID_PRESETS:
    raise LazyRLError(f"unknown sysid_preset {sysid_preset!r}; valid choices: {', '.join(SYSID_PRESETS)}")
  return dict(PRESETS[(env, algo, sysid_preset)])


_FIELDS = {f.name: f for f in dataclasses.fields(Config)}
_HINTS = typing.get_type_hints(Config)


def _coerce(name: str, value: Any) -> Any:
  """Checks ``value`` against the field's type; ints are accepted for floats, lists for tuples."""
  hint = _HINTS[name]
  optional = typing.get_origin(hint) is typing.Union and type(None) in typing.get_args(hint)
  if optional:
    if value is None:
      return None
    hint = next(a for a in typing.get_args(hint) if a is not type(None))
  if hint is bool:
    if not isinstance(value, bool):
      raise LazyRLError(f"config field {name!r} must be a bool (true/false), got {value!r}")
    return value
  if hint is int:
    if isinstance(value, bool) or not isinstance(value, int):
      raise LazyRLError(f"config field {name!r} must be an integer, got {value!r}")
    return value
  if hint is float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
      raise LazyRLError(f"config field {name!r} must be a number, got {value!r}")
    return float(value)
  if hint is str:
    if not isinstance(value, str):
      raise LazyRLError(f"config field {name!r} must be a string, got {value!r}")
    return value
  if typing.get_origin(hint) is tuple:
    n = len(typing.get_args(hint))
    if (not isinstance(value, (list, tuple)) or len(value) != n
        or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
      raise LazyRLError(f"config field {name!r} must be {n} integers, got {value!r}")
    return tuple(value)
  return value


def validate(config: Config) -> Config:
  """Raises :class:`LazyRLError` naming the first impossible value and the valid choices."""
  c = config

  def need(ok: bool, msg: str) -> None:
    if not ok:
      raise LazyRLError(msg)

  spec = registry.get_env_spec(c.env)
  need(c.algo in ALGOS, f"unknown algo {c.algo!r}; valid choices: {', '.join(ALGOS)}")
  need(c.backend in spec.backends,
       f"backend {c.backend!r} is not available for env {c.env!r}; valid choices: {', '.join(spec.backends)}")
  registry.check_mjx_solver(c.mjx_solver, c.backend)
  need(c.matmul_precision in MATMUL_PRECISIONS,
       f"matmul_precision {c.matmul_precision!r} is invalid; valid choices: {', '.join(MATMUL_PRECISIONS)}")
  need(c.sysid_preset in SYSID_PRESETS, f"sysid_preset must be one of {', '.join(SYSID_PRESETS)}")
  need(c.sac_policy in SAC_POLICIES,
       f"sac_policy {c.sac_policy!r} is invalid; valid choices: {', '.join(SAC_POLICIES)}")
  need(c.mm_value_sampling in MM_VALUE_SAMPLINGS,
       f"mm_value_sampling {c.mm_value_sampling!r} is invalid; valid choices: {', '.join(MM_VALUE_SAMPLINGS)}")
  need(c.actor_state_source in ACTOR_STATE_SOURCES,
       f"actor_state_source {c.actor_state_source!r} is invalid; valid choices: {', '.join(ACTOR_STATE_SOURCES)}")
  need(c.actor_loss in ACTOR_LOSSES,
       f"actor_loss {c.actor_loss!r} is invalid; valid choices: {', '.join(ACTOR_LOSSES)}")
  need(c.actor_loss == "sac" or c.is_lamps,
       f"actor_loss {c.actor_loss!r} is LAMPS's (algo lamps, lamps-mm); for algo {c.algo!r} the valid choice is: sac")
  positive = ["num_steps", "epoch_length", "episode_length", "num_eval_episodes", "ensemble_size",
              "num_elites", "model_hidden_size", "model_num_layers", "model_batch_size", "patience",
              "freq_train_model", "effective_model_rollouts_per_step", "num_epochs_to_retain_sac_buffer",
              "num_sac_updates_per_step", "sac_updates_every_steps", "sac_target_update_interval",
              "sac_hidden_size", "sac_batch_size", "pdam_batch_size", "pdam_action_samples",
              "mm_num_values", "mm_model_samples", "model_fit_unroll", "sac_scan_unroll"]
  for name in positive:
    need(getattr(c, name) >= 1, f"config field {name!r} must be >= 1, got {getattr(c, name)!r}")
  for name in ("expert_size", "exploration_to_model_buffer", "initial_exploration_steps", "model_score_chunk"):
    need(getattr(c, name) >= 0, f"config field {name!r} must be >= 0, got {getattr(c, name)!r}")
  for name in ("model_lr", "sac_lr"):
    need(getattr(c, name) > 0, f"config field {name!r} must be > 0, got {getattr(c, name)!r}")
  for name in ("model_wd", "sac_alpha", "sac_tau", "improvement_threshold", "mm_weight"):
    need(getattr(c, name) >= 0, f"config field {name!r} must be >= 0, got {getattr(c, name)!r}")
  for name in ("model_exp_ratio", "real_data_ratio", "sac_gamma", "sac_tau"):
    need(0 <= getattr(c, name) <= 1, f"config field {name!r} must be in [0, 1], got {getattr(c, name)!r}")
  need(0 <= c.policy_exp_ratio <= 1,
       f"config field 'policy_exp_ratio' must be in [0, 1], got {c.policy_exp_ratio!r} "
       f"(the standard SAC actor loss is actor_loss='sac')")
  need(0 <= c.validation_ratio < 1, f"validation_ratio must be in [0, 1), got {c.validation_ratio!r}")
  need(c.num_elites <= c.ensemble_size,
       f"num_elites ({c.num_elites}) must be <= ensemble_size ({c.ensemble_size})")
  need(c.model_min_logvar < c.model_max_logvar, "model_min_logvar must be < model_max_logvar")
  need(c.inject_nonfinite_epoch >= -1,
       f"inject_nonfinite_epoch must be -1 (off) or an epoch >= 0, got {c.inject_nonfinite_epoch!r}")
  need(c.inject_nonfinite_seed >= -1,
       f"inject_nonfinite_seed must be -1 (every seed) or a seed index >= 0, got {c.inject_nonfinite_seed!r}")
  need(c.inject_nonfinite_quantity in NONFINITE_QUANTITIES,
       f"inject_nonfinite_quantity {c.inject_nonfinite_quantity!r} is invalid; valid choices: "
       f"{', '.join(NONFINITE_QUANTITIES)}")
  need(c.num_epochs_train_model is None or c.num_epochs_train_model >= 1,
       f"num_epochs_train_model must be None or >= 1, got {c.num_epochs_train_model!r}")
  need(c.model_train_interval is None or c.model_train_interval >= 1,
       f"model_train_interval must be None or >= 1, got {c.model_train_interval!r}")
  lo_e, hi_e, lo_l, hi_l = c.rollout_schedule
  need(hi_e > lo_e >= 0 and hi_l >= lo_l >= 1,
       f"rollout_schedule must be [min_epoch, max_epoch, min_len, max_len] with max_epoch > min_epoch >= 0 "
       f"and max_len >= min_len >= 1, got {list(c.rollout_schedule)}")
  need(c.rollout_batch_size % c.num_elites == 0,
       f"the rollout batch (effective_model_rollouts_per_step x freq_train_model = {c.rollout_batch_size}) "
       f"must be divisible by num_elites ({c.num_elites})")
  need(c.rollout_buffer_capacity(1) >= c.rollout_batch_size,
       f"the rollout buffer ({c.rollout_buffer_capacity(1)} rows at rollout length 1) must hold one "
       f"rollout batch ({c.rollout_batch_size} rows)")
  return c


def make_config(env: str, algo: str = "lamps", **overrides: Any) -> Config:
  """The paper's configuration of ``algo`` on ``env`` (docs/algorithm.md §1.2), with ``overrides`` applied.

  ``mbpo-sysid-2x`` doubles MBPO-SysID's ``effective_model_rollouts_per_step`` and
  ``num_sac_updates_per_step``, preset or given: ``num_sac_updates_per_step=5`` gives MBPO-SysID 5
  and its 2x variant 10, so one set of overrides keeps the comparison's ratio.

  Raises:
    LazyRLError (a ``ValueError``): unknown env, algo or field name, wrongly typed or impossible
      value; the message names the problem and the valid choices.
  """
  registry.get_env_spec(env)  # unknown env -> error naming the choices
  unknown = sorted(set(overrides) - set(_FIELDS) - {"env", "algo"})
  if unknown:
    raise LazyRLError(f"unknown config field(s) {', '.join(unknown)}; valid fields: {', '.join(sorted(_FIELDS))}")
  for fixed in ("env", "algo"):
    if fixed in overrides:
      raise LazyRLError(f"pass {fixed!r} positionally to make_config, not as an override")
  values = preset(env, algo, overrides.get("sysid_preset", "paper"))
  values.update(overrides)
  values = {k: _coerce(k, v) for k, v in values.items()}
  if algo == "mbpo-sysid-2x":  # 2x is relative to MBPO-SysID: preset or given, its counts double
    values.update({k: 2 * values[k] for k in _DOUBLED_BY_2X})
  return validate(Config(env=env, algo=algo, **values))


def config_from_dict(d: dict[str, Any]) -> Config:
  """Rebuilds a config saved with :meth:`Config.to_dict` (e.g. a run's ``config.json``).

  A field the record lacks takes its default, but for ``actor_loss`` (a record written before the
  field existed) the loss the record trained with: ``"sac"`` for the MBPO family and for a LAMPS
  record with ``policy_exp_ratio > 1`` (the original code's switch to the standard loss; that
  ratio, which the standard loss never reads, becomes 0), else ``"disadvantage"``.
  """
  d = dict(d)
  unknown = sorted(set(d) - set(_FIELDS))
  if unknown:
    raise LazyRLError(f"unknown config field(s) {', '.join(unknown)} in saved config")
  env, algo = d.pop("env"), d.pop("algo", "lamps")
  values = {k: _coerce(k, v) for k, v in d.items()}
  if "actor_loss" not in values:
    old_switch = values.get("policy_exp_ratio", 0.0) > 1
    values["actor_loss"] = "sac" if old_switch or algo not in ("lamps", "lamps-mm") else "disadvantage"
    if old_switch:
      values["policy_exp_ratio"] = 0.0
  return validate(Config(env=env, algo=algo, **values))


def parse_override(text: str) -> tuple[str, Any]:
  """Parses a ``--set key=value`` string into ``(field, typed value)`` (JSON-ish values)."""
  import json  # pylint: disable=import-outside-toplevel
  key, sep, raw = text.partition("=")
  key = key.strip()
  if not sep or not key:
    raise LazyRLError(f"--set expects key=value, got {text!r}")
  if key not in _FIELDS or key in ("env", "algo"):
    raise LazyRLError(f"unknown config field {key!r}; valid fields: "
                      f"{', '.join(sorted(set(_FIELDS) - {'env', 'algo'}))}")
  raw = raw.strip()
  lowered = raw.lower()
  if lowered in ("none", "null"):
    value: Any = None
  elif lowered in ("true", "false"):
    value = lowered == "true"
  else:
    try:
      value = json.loads(raw)
    except json.JSONDecodeError:
      value = raw
  return key, _coerce(key, value)
