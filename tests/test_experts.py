"""Shipped experts (``lazyrl.datasets.experts``): they parse and act; expert files round-trip; bad
files and bad CLI input fail with one line (exit code 2) and overwrite nothing. Training
(``lazyrl.datasets.expert_training``) with Brax's trainers stubbed. CPU only, no physics compiled here."""
from __future__ import annotations

import importlib.util
import json
import os
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lazyrl.datasets import by_name, expert_training, experts
from lazyrl.envs import registry
from lazyrl.errors import ExplorationError

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _script():
  spec = importlib.util.spec_from_file_location("make_exploration", ROOT / "scripts" / "make_exploration.py")
  mod = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(mod)
  return mod


@pytest.fixture(scope="module")
def cli():
  return _script()


def _random_expert_params(env: str, seed: int = 0):
  from brax.training.acme import running_statistics
  desc = {"algo": "ppo", "network": dict(experts.DEFAULT_NETWORK), "env": env,
          "observation_size": registry.get_env_spec(env).observation_size,
          "action_size": registry.get_env_spec(env).action_size}
  nets, _ = experts._networks(experts._network_key(desc))  # pylint: disable=protected-access
  policy = nets.policy_network.init(jax.random.PRNGKey(seed))
  obs = desc["observation_size"]
  nrm = running_statistics.NestedMeanStd(mean=jnp.full((obs,), 0.1), std=jnp.full((obs,), 2.0))
  return (nrm, policy), {"env": env, "algo": "ppo", "network": desc["network"], "backend": "mjx",
                         "evaluation": {"return_mean": 1.0, "return_std": 0.5, "episodes": 10}}


@pytest.mark.parametrize("env", experts.EXPERT_ENVS)
def test_shipped_expert_parses_and_acts(env):
  assert env in experts.shipped_experts(), f"no shipped expert for {env}"
  ex = experts.load_expert(env)
  spec = registry.get_env_spec(env)
  d = ex.description
  assert d["env"] == env and d["observation_layout"] == spec.observation_layout
  assert d["backend"] in spec.backends and d["algo"] in expert_training.TRAINERS and d["algo"] in experts.NETWORKS
  assert d["backend"] == ("generalized" if env == "pusher" else "mjx")  # pusher: docs/small_tasks.md
  assert d["training"]["trainer"] == f"brax.training.agents.{d['algo']}.train"
  for k in ("return_mean", "return_std", "episodes"):
    assert k in d["evaluation"]
  assert d["evaluation"]["episodes"] >= 10
  for k in ("steps", "minutes", "device", "seed", "command", "hyperparameters"):
    assert k in d["training"], k
  assert d["training"]["hyperparameters"]["episode_length"] == min(spec.episode_length, 1000)  # gym's
  assert d["training"]["hyperparameters"]["action_repeat"] == 1
  # small files
  assert (experts.expert_dir(env) / experts.PARAMS_FILE).stat().st_size < 512 * 1024
  normalizer = ex.params[0]  # observations near the training data's mean (the policy is not saturated)
  mean = normalizer.mean if normalizer is not None else jnp.zeros(spec.observation_size)
  std = normalizer.std if normalizer is not None else jnp.ones(spec.observation_size)
  obs = mean + 0.5 * std * jnp.linspace(-1.0, 1.0, spec.observation_size)
  a = ex.policy(deterministic=True)(obs, jax.random.PRNGKey(0))
  assert a.shape == (spec.action_size,)
  assert bool(jnp.all(jnp.isfinite(a))) and bool(jnp.all(jnp.abs(a) <= 1.0))
  batch = jnp.stack([obs, -obs, obs * 0.5])
  s = ex.policy(deterministic=False)(batch, jax.random.PRNGKey(1))
  assert s.shape == (3, spec.action_size)
  assert bool(jnp.all(jnp.abs(s) <= 1.0))
  s2 = ex.policy(deterministic=False)(batch, jax.random.PRNGKey(2))
  assert not np.allclose(s, s2)  # sampled actions differ between keys


def test_expert_round_trip(tmp_path):
  params, desc = _random_expert_params("hopper")
  sha = experts.save_expert(tmp_path / "e", params, desc)
  ex = experts.load_expert(tmp_path / "e", env="hopper")
  assert ex.checksum == sha and ex.description["params_sha256"] == sha
  assert ex.description["observation_layout"] == registry.get_env_spec("hopper").observation_layout
  np.testing.assert_allclose(ex.params[0].mean, params[0].mean)
  np.testing.assert_allclose(ex.params[0].std, params[0].std)
  for a, b in zip(jax.tree_util.tree_leaves(ex.params[1]), jax.tree_util.tree_leaves(params[1])):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  obs = jnp.ones(11)
  ref = experts.policy_apply_fn(ex.description, True)(params, obs, jax.random.PRNGKey(0))
  np.testing.assert_allclose(ex.policy(True)(obs, jax.random.PRNGKey(0)), ref)
  # the JSON file itself, or its folder
  assert experts.load_expert(tmp_path / "e" / "expert.json").checksum == sha


@pytest.fixture()
def expert_copy(tmp_path):
  params, desc = _random_expert_params("hopper")
  experts.save_expert(tmp_path / "e", params, desc)
  return tmp_path / "e"


def test_corrupted_expert_params(expert_copy):
  p = expert_copy / experts.PARAMS_FILE
  data = bytearray(p.read_bytes())
  data[len(data) // 2] ^= 0xFF
  p.write_bytes(bytes(data))
  with pytest.raises(ExplorationError, match="checksum mismatch"):
    experts.load_expert(expert_copy)


def test_truncated_expert_params(expert_copy):
  p = expert_copy / experts.PARAMS_FILE
  data = p.read_bytes()[:100]
  p.write_bytes(data)
  d = json.loads((expert_copy / "expert.json").read_text())
  import hashlib
  d["params_sha256"] = hashlib.sha256(data).hexdigest()  # even with a matching checksum
  (expert_copy / "expert.json").write_text(json.dumps(d))
  with pytest.raises(ExplorationError, match="unreadable or truncated|do not match"):
    experts.load_expert(expert_copy)


def test_bad_expert_description(expert_copy):
  j = expert_copy / "expert.json"
  text = j.read_text()
  j.write_text(text[: len(text) // 2])
  with pytest.raises(ExplorationError, match="unreadable or truncated"):
    experts.load_expert(expert_copy)
  d = json.loads(text)
  j.write_text(json.dumps(dict(d, observation_layout="something-else")))
  with pytest.raises(ExplorationError, match="observation layout"):
    experts.load_expert(expert_copy)
  j.write_text(text)
  with pytest.raises(ExplorationError, match="made for env 'hopper', not 'ant'"):
    experts.load_expert(expert_copy, env="ant")
  with pytest.raises(ExplorationError, match="does not exist"):
    experts.load_expert(expert_copy / "nothing-here")


def test_default_dataset_path_errors(monkeypatch, tmp_path):
  with pytest.raises(ExplorationError, match="unknown env 'nope'"):
    by_name.default_dataset_path("nope")
  with pytest.raises(ExplorationError, match="samples must be a positive integer"):
    by_name.default_dataset_path("ant", 0)
  monkeypatch.setattr(experts, "ASSETS_DIR", tmp_path)  # no shipped experts at all
  with pytest.raises(ExplorationError, match="no shipped expert for env 'ant'.*make_exploration.py --env ant"):
    by_name.default_dataset_path("ant")
  assert experts.shipped_experts() == ()


def test_default_dataset_path_delegates_pointmaze(monkeypatch):
  monkeypatch.setattr(by_name.maze_waypoints, "default_dataset_path",
                      lambda samples=None, seed=0: f"/maze/{samples}/{seed}")
  assert by_name.default_dataset_path("pointmaze") == "/maze/None/0"
  assert by_name.default_dataset_path("pointmaze", 50000) == "/maze/50000/0"
  assert by_name.default_dataset_path("pointmaze", 50000, seed=3) == "/maze/50000/3"


def test_default_samples():
  assert experts.default_samples("ant") == 11000
  assert experts.default_samples("hopper") == 11000
  assert experts.default_samples("humanoid") == 51000


def test_default_samples_follow_the_config_presets():
  """ν's default size is the preset's |ν| (``lazyrl.config``), not a table of its own."""
  from lazyrl.config import make_config
  for env in experts.EXPERT_ENVS:
    c = make_config(env)
    assert experts.default_samples(env) == c.expert_size + c.exploration_to_model_buffer == c.nu_size


def test_expert_training_is_above_experts():
  """expert_training imports experts, never the reverse; the training names live in expert_training."""
  import ast
  mods = set()
  for n in ast.walk(ast.parse(pathlib.Path(experts.__file__).read_text())):
    if isinstance(n, ast.ImportFrom):
      mods |= {n.module or ""} | {f"{n.module}.{a.name}" for a in n.names}
    elif isinstance(n, ast.Import):
      mods |= {a.name for a in n.names}
  assert not any("expert_training" in m for m in mods), mods
  assert expert_training.experts is experts
  for name in ("train_expert", "PPO_HPARAMS", "SAC_HPARAMS", "TRAINERS", "DEFAULT_TRAINER", "HPARAMS",
               "SAC_EPOCH_STEPS", "_StopTraining", "_brax_jax_compat", "_read_brax_checkpoint"):
    assert hasattr(expert_training, name) and not hasattr(experts, name), name
  for gone in ("_strong", "EXPERT_SIZE", "INITIAL_EXPLORATION"):  # lazyrl.util.jax_utils.strong, lazyrl.config
    assert not hasattr(experts, gone), gone


def test_cache_dir(monkeypatch, tmp_path):
  from lazyrl.util.cache import cache_dir
  monkeypatch.setenv("LAZYRL_CACHE_DIR", str(tmp_path))
  assert cache_dir() == tmp_path
  p = by_name.cached_dataset_path("ant", "ab" * 32, 11000, 0)
  assert p.parent == tmp_path / "exploration"
  assert "ant" in p.name and "abababab" in p.name and "11000" in p.name and "seed0" in p.name
  monkeypatch.delenv("LAZYRL_CACHE_DIR")
  assert cache_dir() == pathlib.Path.home() / ".cache" / "lazyrl"


# ---- CLI: one line, exit 2, nothing overwritten ------------------------------------------------


def _run(cli, capsys, *argv):
  with pytest.raises(SystemExit) as e:
    rc = cli.main(list(argv))
    raise SystemExit(rc)
  err = capsys.readouterr().err.strip()
  return e.value.code, err


@pytest.mark.parametrize("argv,msg", [
    (["--env", "nope", "--out", "x.npz"], "unknown env 'nope'"),
    (["--env", "ant", "--samples", "0", "--out", "x.npz"], "--samples must be >= 1"),
    (["--env", "ant", "--samples", "ten", "--out", "x.npz"], "--samples must be an integer"),
    (["--env", "ant", "--seed", "-1", "--out", "x.npz"], "--seed must be >= 0"),
    (["--env", "ant", "--seed", str(2**32), "--out", "x.npz"], "--seed must be < 4294967296"),
    (["--env", "ant", "--minutes", "0", "--train-only"], "positive number"),
    (["--env", "ant", "--backend", "warp", "--out", "x.npz"], "backend 'warp'"),
    (["--env", "ant", "--expert", "shipped"], "--out FILE is required"),
    (["--env", "ant", "--expert", "shipped", "--minutes", "3", "--out", "x.npz"], "only apply when training"),
    (["--env", "ant", "--eval-episodes", "3", "--out", "x.npz"], ">= 10"),
    (["--env", "hopper", "--mjx-solver", "newton", "--train-only"], "mjx_solver 'newton' is invalid; valid choices: brax, fast"),
    (["--env", "hopper", "--mjx-solver", "fast", "--backend", "generalized", "--train-only"], "needs backend 'mjx'"),
    (["--env", "hopper", "--expert", "shipped", "--mjx-solver", "fast", "--out", "x.npz"], "only apply when training"),
    (["--env", "ant", "--ppo-overrides", "{bad", "--train-only"], "not valid JSON"),
    (["--env", "ant", "--ppo-overrides", '{"bogus": 1}', "--train-only"], "unknown or fixed"),
    (["--env", "hopper", "--trainer", "td3", "--train-only"], "unknown --trainer 'td3'; valid choices: ppo, sac"),
    (["--env", "hopper", "--trainer", "ppo", "--sac-overrides", "{}", "--train-only"], "--sac-overrides applies to --trainer sac"),
    (["--env", "hopper", "--ppo-overrides", "{}", "--train-only"], "--ppo-overrides applies to --trainer ppo"),
    (["--env", "hopper", "--sac-overrides", '{"num_minibatches": 4}', "--train-only"], "unknown or fixed sac.train arguments"),
    (["--env", "hopper", "--sac-overrides", "[1]", "--train-only"], "must be a JSON object"),
    (["--env", "ant", "--expert", "shipped", "--trainer", "sac", "--out", "x.npz"], "only apply when training"),
    (["--env", "pointmaze", "--trainer", "sac", "--out", "x.npz"], "pointmaze has no expert"),
    (["--out", "x.npz"], "required"),
    (["--env", "pointmaze", "--expert", "shipped", "--out", "x.npz"], "pointmaze has no expert"),
])
def test_cli_bad_input(cli, capsys, tmp_path, monkeypatch, argv, msg):
  monkeypatch.chdir(tmp_path)
  code, err = _run(cli, capsys, *argv)
  assert code == 2
  assert len(err.splitlines()) == 1 and msg in err and "Traceback" not in err
  assert not (tmp_path / "x.npz").exists()


def test_cli_never_overwrites(cli, capsys, tmp_path, monkeypatch):
  monkeypatch.chdir(tmp_path)
  out = tmp_path / "x.npz"
  out.write_bytes(b"precious")
  code, err = _run(cli, capsys, "--env", "ant", "--expert", "shipped", "--out", str(out))
  assert code == 2 and "exists; pass --overwrite" in err and len(err.splitlines()) == 1
  assert out.read_bytes() == b"precious"
  (tmp_path / "experts" / "ant").mkdir(parents=True)
  (tmp_path / "experts" / "ant" / "expert.json").write_text("{}")
  code, err = _run(cli, capsys, "--env", "ant", "--train-only")
  assert code == 2 and "already holds an expert" in err
  assert (tmp_path / "experts" / "ant" / "expert.json").read_text() == "{}"


def test_cli_corrupted_expert(cli, capsys, tmp_path, expert_copy):
  p = expert_copy / experts.PARAMS_FILE
  p.write_bytes(p.read_bytes()[:-7])
  out = tmp_path / "x.npz"
  code, err = _run(cli, capsys, "--env", "hopper", "--expert", str(expert_copy), "--out", str(out))
  assert code == 2 and "checksum mismatch" in err and len(err.splitlines()) == 1
  assert not out.exists()
  code, err = _run(cli, capsys, "--env", "ant", "--expert", str(tmp_path / "missing"), "--out", str(out))
  assert code == 2 and "does not exist" in err


def test_cli_expert_of_another_env(cli, capsys, tmp_path, expert_copy):
  code, err = _run(cli, capsys, "--env", "ant", "--expert", str(expert_copy),
                   "--out", str(tmp_path / "x.npz"))
  assert code == 2 and "made for env 'hopper', not 'ant'" in err


@pytest.mark.parametrize("setting", ["dir", "off"])
def test_compilation_cache_is_enabled_in_the_chosen_directory(setting, tmp_path):
  """``lazyrl.util.cache.enable_compilation_cache`` (what train.py calls) in a fresh process: programs
  land in ``$LAZYRL_COMPILE_CACHE``; ``off`` leaves JAX's cache off. (This test process has its own
  cache configured, which the function keeps: checked last.)"""
  import subprocess
  import sys as _sys
  from lazyrl.util.cache import enable_compilation_cache
  target = tmp_path / "jit-cache"
  code = ("import jax; from lazyrl.util.cache import enable_compilation_cache as e; d = e(); "
          "jax.config.update('jax_persistent_cache_min_compile_time_secs', 0); "
          "jax.block_until_ready(jax.jit(lambda x: x * 2 + 1)(1.0)); print(d)")
  env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
  env.update(LAZYRL_COMPILE_CACHE=str(target) if setting == "dir" else "off", JAX_PLATFORMS="cpu")
  out = subprocess.run([_sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
  if setting == "dir":
    assert out.stdout.strip().splitlines()[-1] == str(target) and any(target.iterdir())
  else:
    assert out.stdout.strip().splitlines()[-1] == "None" and not target.exists()
  import jax
  before = jax.config.jax_compilation_cache_dir
  if before:  # conftest's test cache (LAZYRL_TEST_JAX_CACHE="" turns it off)
    assert enable_compilation_cache(tmp_path / "other") == before  # an existing cache is kept


@pytest.mark.parametrize("solver", ["brax", "fast"])
def test_train_expert_builds_its_env_with_the_solver(monkeypatch, solver):
  """train_expert trains in ``registry.make_env(env, backend, mjx_solver)``: the solver reaches it."""
  seen = []

  class Stop(Exception):
    pass

  def fake_make_env(name, backend="mjx", mjx_solver="brax"):
    seen.append((name, backend, mjx_solver))
    raise Stop

  monkeypatch.setattr(expert_training.registry, "make_env", fake_make_env)
  with pytest.raises(Stop):
    expert_training.train_expert("hopper", num_timesteps=10, mjx_solver=solver)
  assert seen == [("hopper", "mjx", solver)]


def test_train_expert_sac_keeps_the_best_policy_from_brax_checkpoints(monkeypatch, tmp_path):
  """trainer="sac": Brax's SAC trainer has no params hook, so train_expert reads the policy back
  from the checkpoint Brax writes before each evaluation; the best evaluated one is kept and
  checkpointed, and it saves, loads and acts as a lazyrl expert. (brax's sac.train is replaced by a
  stand-in that writes real Brax checkpoints of freshly initialised SAC networks: no physics.)"""
  from brax.training import checkpoint as brax_checkpoint
  from brax.training.acme import running_statistics, specs
  from brax.training.agents.sac import networks as sac_networks
  from brax.training.agents.sac import train as sac

  spec = registry.get_env_spec("hopper")
  nets = sac_networks.make_sac_networks(spec.observation_size, spec.action_size,
                                        preprocess_observations_fn=running_statistics.normalize)
  returns = {5000: 10.0, 10000: 30.0, 15000: 20.0}
  written, seen = {}, {}

  def fake_train(environment, num_timesteps, episode_length, checkpoint_logdir, progress_fn,
                 num_evals, num_eval_envs, deterministic_eval, seed, **kw):
    seen.update(kw, num_timesteps=num_timesteps, episode_length=episode_length,
                num_evals=num_evals, num_eval_envs=num_eval_envs, deterministic_eval=deterministic_eval)
    assert os.path.isdir(checkpoint_logdir)
    progress_fn(0, {"eval/episode_reward": 1.0, "eval/episode_reward_std": 0.0})
    cfg = brax_checkpoint.network_config(spec.observation_size, spec.action_size, True,
                                         sac_networks.make_sac_networks)
    for i, (step, ret) in enumerate(returns.items()):
      nrm = running_statistics.init_state(specs.Array((spec.observation_size,), jnp.float32))
      nrm = nrm.replace(mean=jnp.full((spec.observation_size,), 0.1 * i))
      policy = nets.policy_network.init(jax.random.PRNGKey(i))
      brax_checkpoint.save(checkpoint_logdir, step, (nrm, policy), cfg)
      written[step] = policy
      progress_fn(step, {"eval/episode_reward": ret, "eval/episode_reward_std": 1.0})
    return None, None, {}

  monkeypatch.setattr(sac, "train", fake_train)
  monkeypatch.setattr(expert_training.registry, "make_env", lambda *a, **k: object())
  kept = []
  params, desc = expert_training.train_expert(
      "hopper", trainer="sac", num_timesteps=15000, epoch_steps=5000, eval_episodes=10,
      overrides={"num_envs": 32, "batch_size": 256, "grad_updates_per_step": 16},
      checkpoint_fn=lambda p, d: kept.append(d["evaluation"]["return_mean"]))
  assert seen["num_envs"] == 32 and seen["grad_updates_per_step"] == 16
  assert seen["reward_scaling"] == expert_training.SAC_HPARAMS["hopper"]["reward_scaling"]
  assert seen["num_evals"] == 4 and seen["deterministic_eval"] and seen["num_eval_envs"] == 10
  assert kept == [10.0, 30.0]  # improvements only
  assert desc["algo"] == "sac" and desc["network"] == experts.DEFAULT_SAC_NETWORK
  assert desc["training"]["trainer"] == "brax.training.agents.sac.train"
  assert desc["evaluation"]["return_mean"] == 30.0 and desc["training"]["steps"] == 10000
  assert [h[0] for h in desc["training"]["history"]] == [0, 5000, 10000, 15000]
  for a, b in zip(jax.tree_util.tree_leaves(params[1]), jax.tree_util.tree_leaves(written[10000])):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  np.testing.assert_allclose(params[0].mean, 0.1)
  sha = experts.save_expert(tmp_path / "sac", params, desc)
  ex = experts.load_expert(tmp_path / "sac", env="hopper")
  assert ex.checksum == sha and ex.description["algo"] == "sac"
  obs = jnp.linspace(-1.0, 1.0, spec.observation_size)
  a = ex.policy(deterministic=True)(obs, jax.random.PRNGKey(0))
  logits = nets.policy_network.apply(params[0], params[1], obs)
  np.testing.assert_allclose(a, jnp.tanh(logits[:spec.action_size]), rtol=1e-5, atol=1e-6)


def test_train_expert_rejects_unknown_trainer():
  with pytest.raises(ExplorationError, match="unknown trainer 'td3'; valid choices: ppo, sac"):
    expert_training.train_expert("hopper", trainer="td3")


def test_warm_start_params_hold_the_experts_policy_and_normaliser():
  """--init-from: Brax's ``restore_params`` built from the shipped (PPO) ant expert hold its policy
  leaves unchanged and a running-statistics state whose mean and std are the expert's, counted as
  its training steps, with summed_variance = std² · count (Welford's sum, closed form)."""
  from brax.training.acme import running_statistics
  ex = experts.load_expert("ant")
  stats, policy, value = expert_training.warm_start_params(
      ex, "ant", "ppo", expert_training.PPO_HPARAMS["ant"])
  assert value is None
  assert isinstance(stats, running_statistics.RunningStatisticsState)
  steps = ex.description["training"]["steps"]
  assert int(stats.count) == steps
  np.testing.assert_array_equal(np.asarray(stats.mean), np.asarray(ex.params[0].mean))
  np.testing.assert_array_equal(np.asarray(stats.std), np.asarray(ex.params[0].std))
  np.testing.assert_allclose(np.asarray(stats.summed_variance, np.float64) / steps,
                             np.asarray(ex.params[0].std, np.float64) ** 2, rtol=1e-6)
  for a, b in zip(jax.tree_util.tree_leaves(policy), jax.tree_util.tree_leaves(ex.params[1])):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  # one more batch moves the state as Brax's own update does: the mean barely, at this count
  obs = jnp.ones((4, ex.description["observation_size"]))
  moved = running_statistics.update(stats, obs)
  assert int(moved.count) == steps + 4
  np.testing.assert_allclose(np.asarray(moved.mean), np.asarray(stats.mean), atol=1e-5)


@pytest.mark.parametrize("env, trainer, match", [
    ("ant", "sac", "continues PPO trainings only, not SAC"),
    ("hopper", "ppo", "made for env 'ant', not 'hopper'"),
])
def test_warm_start_params_refuse_what_they_cannot_continue(env, trainer, match):
  with pytest.raises(ExplorationError, match=match):
    expert_training.warm_start_params(experts.load_expert("ant"), env, trainer,
                                      expert_training.PPO_HPARAMS["ant"])


def test_warm_start_params_refuse_a_sac_expert():
  with pytest.raises(ExplorationError, match="a SAC expert; --init-from needs a PPO one"):
    expert_training.warm_start_params(experts.load_expert("hopper"), "hopper", "ppo",
                                      expert_training.PPO_HPARAMS["hopper"])


def _stub_ppo(monkeypatch, script):
  """Replaces Brax's ppo.train (and the env) by a stand-in that records its arguments and plays
  ``script``, a list of (step, return, policy): as Brax does, the restored state's evaluation at
  step 0, then per later step policy_params_fn (the restored normaliser and value with ``policy``,
  None meaning the restored one) before that step's evaluation. Returns the recorded arguments."""
  from brax.training.agents.ppo import train as ppo
  seen = {}

  def fake_train(environment, progress_fn, policy_params_fn, seed, **kw):
    seen.update(kw)
    restored = kw["restore_params"]
    for step, ret, policy in script:
      if step > 0:
        policy_params_fn(step, None, (restored[0], restored[1] if policy is None else policy, restored[2]))
      progress_fn(step, {"eval/episode_reward": ret, "eval/episode_reward_std": 0.0})
    return None, None, {}

  monkeypatch.setattr(ppo, "train", fake_train)
  monkeypatch.setattr(expert_training.registry, "make_env", lambda *a, **k: object())
  return seen


def test_train_expert_init_from_restores_the_policy_and_records_where_it_started(monkeypatch):
  """train_expert(init_from=...) hands Brax's ppo.train the expert as ``restore_params`` with a
  fresh value function, and the description names the expert and counts the steps before."""
  ex = experts.load_expert("ant")
  seen = _stub_ppo(monkeypatch, [(0, 1.0, None), (1000, 5.0, None)])
  params, desc = expert_training.train_expert("ant", num_timesteps=1000, epoch_steps=1000,
                                              eval_episodes=10, init_from=ex)
  assert seen["restore_value_fn"] is False and seen["restore_params"][2] is None
  for a, b in zip(jax.tree_util.tree_leaves(params[1]), jax.tree_util.tree_leaves(ex.params[1])):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  before = ex.description["training"]
  assert desc["training"]["init_from"] == dict(params_sha256=ex.checksum, steps=before["steps"],
                                               return_mean=ex.description["evaluation"]["return_mean"],
                                               value_function="fresh")  # the shipped ant keeps none
  assert desc["training"]["steps_before"] == before.get("steps_before", 0) + before["steps"]
  assert desc["training"]["steps"] == 1000


@pytest.mark.parametrize("extra, match", [
    (["--expert", "shipped", "--out", "x.npz"], "only apply when training"),
    (["--trainer", "sac", "--train-only"], "--init-from continues PPO trainings only; --trainer is sac"),
])
def test_make_exploration_init_from_bad_input(cli, capsys, tmp_path, extra, match):
  code = cli.main(["--env", "ant", "--init-from", "shipped", "--expert-out", str(tmp_path / "e")] + extra)
  err = capsys.readouterr().err.strip()
  assert code == 2 and len(err.splitlines()) == 1 and match in err
  assert not (tmp_path / "e").exists()


def test_a_continued_training_keeps_its_start_when_nothing_beats_it(monkeypatch):
  """With init_from, the step-0 evaluation (Brax evaluates the restored policy before its first
  update) is a candidate: when every later evaluation is lower, the start is what is kept."""
  ex = experts.load_expert("ant")
  worse = jax.tree_util.tree_map(jnp.zeros_like, ex.params[1])
  kept = []
  _stub_ppo(monkeypatch, [(0, 9.0, None), (1000, 5.0, worse)])
  params, desc = expert_training.train_expert(
      "ant", num_timesteps=1000, epoch_steps=1000, eval_episodes=10, init_from=ex,
      checkpoint_fn=lambda p, d: kept.append(d["evaluation"]["return_mean"]))
  assert kept == [9.0] and desc["evaluation"]["return_mean"] == 9.0 and desc["training"]["steps"] == 0
  assert [h[1] for h in desc["training"]["history"]] == [9.0, 5.0]
  for a, b in zip(jax.tree_util.tree_leaves(params[1]), jax.tree_util.tree_leaves(ex.params[1])):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def _ppo_state(env: str, seed: int):
  """A PPO training's (running-statistics normaliser, policy, value) for ``env``, as Brax's
  ppo.train hands them to policy_params_fn (fresh networks, normaliser updated on random rows)."""
  from brax.training.acme import running_statistics, specs
  ex = experts.load_expert(env)
  nets, _ = experts._networks(experts._network_key(ex.description))  # pylint: disable=protected-access
  k1, k2, k3 = jax.random.split(jax.random.PRNGKey(seed), 3)
  obs = ex.description["observation_size"]
  stats = running_statistics.init_state(specs.Array((obs,), jnp.float32))
  stats = running_statistics.update(stats, jax.random.normal(k3, (37, obs)) * 2.0 + 1.0)
  return stats, nets.policy_network.init(k1), nets.value_network.init(k2)


def test_a_ppo_expert_saved_with_its_value_function_continues_from_all_of_it(tmp_path, monkeypatch):
  """save_expert with (normaliser, policy, value) writes the resume file, expert.json names its
  checksum, and warm_start_params then restores the value function and the normaliser's running
  sums exactly (restore_value_fn=True); the policy file and the expert itself are unchanged by it."""
  stats, policy, value = _ppo_state("ant", 3)
  desc = dict(experts.load_expert("ant").description)
  desc.pop("params_sha256")
  experts.save_expert(tmp_path / "e", (stats, policy), desc)
  without = (tmp_path / "e" / experts.PARAMS_FILE).read_bytes()
  sha = experts.save_expert(tmp_path / "e", (stats, policy, value), desc)
  assert (tmp_path / "e" / experts.PARAMS_FILE).read_bytes() == without
  ex = experts.load_expert(tmp_path / "e", env="ant")
  assert ex.checksum == sha and ex.description["resume"]["file"] == experts.RESUME_FILE
  sums, restored_value = experts.load_resume(ex)
  for a, b in zip(jax.tree_util.tree_leaves(restored_value), jax.tree_util.tree_leaves(value)):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  got, got_policy, got_value = expert_training.warm_start_params(
      ex, "ant", "ppo", expert_training.PPO_HPARAMS["ant"])
  assert int(got.count) == int(stats.count) == 37
  for k in ("mean", "std", "summed_variance"):
    np.testing.assert_array_equal(np.asarray(getattr(got, k)), np.asarray(getattr(stats, k)))
  assert got_value is not None
  seen = _stub_ppo(monkeypatch, [(0, 1.0, None)])
  params, desc2 = expert_training.train_expert("ant", num_timesteps=1000, epoch_steps=1000,
                                               eval_episodes=10, init_from=ex)
  assert seen["restore_value_fn"] is True and len(params) == 3
  assert desc2["training"]["init_from"]["value_function"] == "restored"


def test_an_expert_saved_without_a_value_function_drops_a_stale_resume_entry(tmp_path):
  stats, policy, value = _ppo_state("ant", 4)
  desc = dict(experts.load_expert("ant").description)
  experts.save_expert(tmp_path / "e", (stats, policy, value), desc)
  assert "resume" in json.loads((tmp_path / "e" / experts.DESCRIPTION_FILE).read_text())
  experts.save_expert(tmp_path / "e", (stats, policy), desc)
  ex = experts.load_expert(tmp_path / "e", env="ant")
  assert "resume" not in ex.description and experts.load_resume(ex) is None


@pytest.mark.parametrize("damage, match", [
    ("flip", "checksum mismatch \\(the resume file is corrupted or was edited\\)"),
    ("delete", "resume file does not exist or is unreadable"),
])
def test_a_damaged_resume_file_fails_in_one_line(tmp_path, damage, match):
  stats, policy, value = _ppo_state("ant", 5)
  experts.save_expert(tmp_path / "e", (stats, policy, value), dict(experts.load_expert("ant").description))
  path = tmp_path / "e" / experts.RESUME_FILE
  if damage == "flip":
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
  else:
    path.unlink()
  ex = experts.load_expert(tmp_path / "e", env="ant")  # acting needs no resume file
  with pytest.raises(ExplorationError, match=match):
    experts.load_resume(ex)
