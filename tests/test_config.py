"""Presets of docs/algorithm.md §1.2, derived quantities, and rejection of bad values."""
import pytest

import lazyrl
from lazyrl import config as cfg
from lazyrl.errors import LazyRLError


@pytest.mark.parametrize("env,rollouts,updates,hidden,lr,patience,interval", [
    ("halfcheetah", 400, 20, 512, 3e-4, 5, 1), ("hopper", 100, 20, 512, 3e-4, 5, 4),
    ("walker2d", 400, 20, 1024, 1e-4, 10, 4), ("ant", 400, 20, 1024, 1e-4, 10, 4),
    ("humanoid", 400, 20, 1024, 1e-4, 10, 4), ("pointmaze", 400, 20, 512, 3e-4, 5, 4)])
def test_lamps_presets_match_spec_table(env, rollouts, updates, hidden, lr, patience, interval):
  c = lazyrl.make_config(env)
  assert (c.effective_model_rollouts_per_step, c.num_sac_updates_per_step) == (rollouts, updates)
  assert (c.sac_hidden_size, c.sac_lr, c.patience, c.sac_target_update_interval) == (hidden, lr, patience, interval)
  assert (c.ensemble_size, c.num_elites, c.model_hidden_size, c.model_num_layers) == (7, 5, 200, 4)
  assert c.num_eval_episodes == 5 and c.train_interval == 125 and c.freq_train_model == 250


def test_special_values():
  assert lazyrl.make_config("humanoid").expert_size == 50_000
  assert lazyrl.make_config("humanoid").num_epochs_to_retain_sac_buffer == 5
  assert lazyrl.make_config("halfcheetah").sac_automatic_entropy_tuning
  assert not lazyrl.make_config("ant").sac_automatic_entropy_tuning
  maze = lazyrl.make_config("pointmaze")
  assert maze.policy_exp_ratio == 0.5 and maze.deterministic_policy and maze.epoch_length == 800
  assert maze.nu_size == 10_000 and lazyrl.make_config("ant").nu_size == 11_000
  assert lazyrl.make_config("ant").rollout_batch_size == 100_000
  assert lazyrl.make_config("hopper").rollout_batch_size == 25_000
  assert lazyrl.make_config("ant", "mbpo").initial_exploration_steps == 10_000
  assert lazyrl.make_config("reacher", "mbpo").initial_exploration_steps == 5000  # upstream mbrl-lib
  assert lazyrl.make_config("reacher", "lamps").initial_exploration_steps == 1000
  assert lazyrl.make_config("ant", "mbpo").train_interval == 250
  assert lazyrl.make_config("ant", "mbpo").nu_size == 0
  assert lazyrl.make_config("ant", "mbpo-sysid").env_steps_multiplier == 2


def test_sysid_presets():
  paper = lazyrl.make_config("hopper", "mbpo-sysid")
  assert (paper.effective_model_rollouts_per_step, paper.num_sac_updates_per_step) == (400, 40)
  double = lazyrl.make_config("hopper", "mbpo-sysid-2x")
  assert (double.effective_model_rollouts_per_step, double.num_sac_updates_per_step) == (800, 80)
  given = dict(effective_model_rollouts_per_step=100, num_sac_updates_per_step=5)
  sysid, two = (lazyrl.make_config("reacher", a, **given) for a in ("mbpo-sysid", "mbpo-sysid-2x"))
  assert (sysid.effective_model_rollouts_per_step, sysid.num_sac_updates_per_step) == (100, 5)
  assert (two.effective_model_rollouts_per_step, two.num_sac_updates_per_step) == (200, 10)
  repo = lazyrl.make_config("humanoid", "mbpo-sysid", sysid_preset="repo")
  assert (repo.effective_model_rollouts_per_step, repo.num_sac_updates_per_step) == (1000, 40)
  assert lazyrl.make_config("halfcheetah", "mbpo").num_steps == 400_000


def test_presets_are_one_table():
  """``PRESETS`` holds every env x algo x sysid_preset; ``preset`` is a copy of its entry, and
  ``sysid_preset`` changes only the MBPO-SysIDs' values."""
  from lazyrl.envs.registry import env_names
  assert set(cfg.PRESETS) == {(e, a, s) for e in env_names() for a in cfg.ALGOS for s in cfg.SYSID_PRESETS}
  for (env, algo, sp), values in cfg.PRESETS.items():
    got = cfg.preset(env, algo, sp)
    assert got == values and got is not values
    other = cfg.PRESETS[(env, algo, "repo" if sp == "paper" else "paper")]
    assert (values == other) or algo in ("mbpo-sysid", "mbpo-sysid-2x")
  assert cfg.preset("hopper", "mbpo-sysid", "repo")["num_sac_updates_per_step"] == 30


def test_actor_loss_is_a_field():
  """LAMPS and LAMPS-MM train the disadvantage actor loss, the MBPO family the standard one;
  LAMPS may take the standard loss, the MBPO family only it; ``policy_exp_ratio`` is a probability."""
  for algo in cfg.ALGOS:
    want = "disadvantage" if algo in ("lamps", "lamps-mm") else "sac"
    assert lazyrl.make_config("hopper", algo).actor_loss == want
  assert lazyrl.make_config("hopper", "lamps", actor_loss="sac").actor_loss == "sac"
  for overrides, algo, needle in [
      (dict(actor_loss="pg"), "lamps", "actor_loss 'pg' is invalid; valid choices: disadvantage, sac"),
      (dict(actor_loss="disadvantage"), "mbpo-sysid",
       "actor_loss 'disadvantage' is LAMPS's (algo lamps, lamps-mm); for algo 'mbpo-sysid' the valid choice is: sac"),
      (dict(policy_exp_ratio=2.0), "lamps",
       "config field 'policy_exp_ratio' must be in [0, 1], got 2.0 (the standard SAC actor loss is actor_loss='sac')")]:
    with pytest.raises(LazyRLError) as e:
      lazyrl.make_config("hopper", algo, **overrides)
    assert str(e.value) == needle


@pytest.mark.parametrize("algo,ratio,loss,ratio_read", [
    ("lamps", 0.0, "disadvantage", 0.0), ("lamps-mm", 0.5, "disadvantage", 0.5), ("lamps", 2.0, "sac", 0.0),
    ("mbpo", 0.0, "sac", 0.0), ("mbpo-sysid-2x", 0.0, "sac", 0.0)])
def test_records_from_before_actor_loss_read_as_they_trained(algo, ratio, loss, ratio_read):
  """A record without ``actor_loss`` (written before the field existed): the loss it trained with,
  ``policy_exp_ratio > 1`` being the original code's switch to the standard loss."""
  old = lazyrl.make_config("pointmaze", algo).to_dict()
  del old["actor_loss"]
  old["policy_exp_ratio"] = ratio
  c = cfg.config_from_dict(old)
  assert (c.actor_loss, c.policy_exp_ratio) == (loss, ratio_read)
  assert cfg.config_from_dict(c.to_dict()) == c


def test_rollout_schedule_matches_spec():
  hopper, ant, humanoid = (lazyrl.make_config(e) for e in ("hopper", "ant", "humanoid"))
  assert hopper.rollout_length(0) == 1 and hopper.rollout_length(149) == 15
  assert ant.rollout_length(98) == 24 and ant.rollout_length(99) == 25 and ant.rollout_length(140) == 25
  assert humanoid.rollout_length(149) == 12 == humanoid.max_rollout_length
  # against the float formula of docs/algorithm.md, away from exact integer boundaries
  for c in (hopper, ant, humanoid):
    lo_e, hi_e, lo_l, hi_l = c.rollout_schedule
    for e in range(c.num_epochs):
      x = e + 1
      ref = lo_l if x <= lo_e else lo_l + min(1, (x - lo_e) / (hi_e - lo_e)) * (hi_l - lo_l)
      assert c.rollout_length(e) == int(ref + 1e-9)
  assert ant.max_rollout_buffer_capacity == 25 * 100_000 * 4


def test_config_is_hashable_and_equal():
  assert hash(lazyrl.make_config("ant")) == hash(lazyrl.make_config("ant"))
  assert lazyrl.make_config("ant") != lazyrl.make_config("ant", patience=3)
  c = lazyrl.make_config("ant", patience=3)
  assert cfg.config_from_dict(c.to_dict()) == c


@pytest.mark.parametrize("overrides,needle", [
    (dict(bogus=1), "unknown config field(s) bogus"),
    (dict(num_elites=9), "num_elites (9) must be <= ensemble_size (7)"),
    (dict(sac_batch_size=-1), "'sac_batch_size' must be >= 1"),
    (dict(ensemble_size=0), "'ensemble_size' must be >= 1"),
    (dict(patience=2.5), "'patience' must be an integer"),
    (dict(sac_lr="fast"), "'sac_lr' must be a number"),
    (dict(sac_gamma=1.5), "'sac_gamma' must be in [0, 1]"),
    (dict(validation_ratio=1.0), "validation_ratio must be in [0, 1)"),
    (dict(model_score_chunk=-1), "'model_score_chunk' must be >= 0"),
    (dict(sac_policy="beta"), "valid choices: gaussian, deterministic"),
    (dict(actor_state_source="x"), "valid choices: mixture, exploration, policy_buffer"),
    (dict(mm_value_sampling="some"), "mm_value_sampling 'some' is invalid; valid choices: all, one"),
    (dict(rollout_schedule=(5, 1, 1, 1)), "rollout_schedule"),
    (dict(backend="warp"), "valid choices"),
    (dict(matmul_precision="tf32"), "matmul_precision 'tf32' is invalid; valid choices: default, float32, tensorfloat32, bfloat16"),
    (dict(mjx_solver="newton"), "mjx_solver 'newton' is invalid; valid choices: brax, fast"),
    (dict(mjx_solver="fast", backend="generalized"), "mjx_solver 'fast' needs backend 'mjx'"),
    (dict(effective_model_rollouts_per_step=3, freq_train_model=3), "divisible by num_elites"),
])
def test_bad_values_are_rejected(overrides, needle):
  with pytest.raises(ValueError) as e:
    lazyrl.make_config("ant", **overrides)
  assert needle in str(e.value)
  assert "\n" not in str(e.value)


def test_unknown_env_and_algo():
  with pytest.raises(LazyRLError, match="valid choices: ant, halfcheetah"):
    lazyrl.make_config("cartpole")
  with pytest.raises(LazyRLError, match="valid choices: lamps, mbpo"):
    lazyrl.make_config("ant", "pets")


@pytest.mark.parametrize("text,expected", [
    ("patience=3", ("patience", 3)), ("sac_lr=1e-3", ("sac_lr", 1e-3)),
    ("num_epochs_train_model=none", ("num_epochs_train_model", None)),
    ("sac_automatic_entropy_tuning=false", ("sac_automatic_entropy_tuning", False)),
    ("rollout_schedule=[1,2,1,3]", ("rollout_schedule", (1, 2, 1, 3))),
    ("actor_state_source=exploration", ("actor_state_source", "exploration"))])
def test_parse_override(text, expected):
  assert cfg.parse_override(text) == expected


@pytest.mark.parametrize("text", ["patience", "nope=1", "patience=abc", "env=ant", "sac_tau=[1]"])
def test_parse_override_rejects(text):
  with pytest.raises(LazyRLError):
    cfg.parse_override(text)


@pytest.mark.parametrize("precision, needle", [("default", "precision = [DEFAULT, DEFAULT]"),
                                               ("tensorfloat32", "precision = [HIGH, HIGH]"),
                                               ("float32", "precision = [HIGHEST, HIGHEST]"),
                                               ("bfloat16", "lhs_precision_type = bf16")])
def test_matmul_precision_is_the_dot_the_name_says(precision, needle):
  """``bfloat16`` is a bf16 × bf16 → f32 dot, not JAX's name for its default precision (TF32 on GPUs)."""
  import jax
  import jax.numpy as jnp
  from lazyrl.util.jax_utils import matmul_precision
  config = cfg.make_config("halfcheetah", matmul_precision=precision)
  a = jnp.ones((4, 4))
  with matmul_precision(config):
    text = jax.jit(lambda x: x @ x).lower(a).as_text()
  dot = next(line for line in text.splitlines() if "dot_general" in line)
  assert needle in dot
