"""The benchmark scripts on a tiny config: the JSON they write, the
floor arithmetic, and their bad-input exits. No timing is asserted here (timings live in
``benchmarks/``)."""
import json
import os
import sys

import numpy as np
import pytest

import lazyrl

from engine_helpers import TINY, exploration, tiny_config

BENCH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks")
sys.path.insert(0, BENCH)
import floor  # noqa: E402
import iteration_time  # noqa: E402

TINY_SET = [x for k, v in TINY.items() for x in ("--set", f"{k}={json.dumps(list(v) if isinstance(v, tuple) else v)}")]
REQUIRED = ("device", "env", "algo", "seeds", "epoch_s", "floor_s", "compile_s", "peak_memory_bytes",
            "jax_version", "commit", "date")


@pytest.fixture(scope="module")
def result(tmp_path_factory):
  out = tmp_path_factory.mktemp("bench")
  argv = ["--env", "pointmaze", "--seeds", "1", "--epochs", "1", "--warmup", "0",
          "--exploration", "random", "--out", str(out), "--tag", "t"] + TINY_SET
  assert iteration_time.main(argv) == 0
  files = os.listdir(out)
  assert files == ["iteration_pointmaze_lamps_1seeds_cpu_t.json"]
  with open(out / files[0]) as f:
    return json.load(f)


def test_iteration_time_json_has_the_required_keys(result):
  assert set(REQUIRED) <= set(result)
  assert result["device"] == "cpu" and result["env"] == "pointmaze" and result["algo"] == "lamps"
  assert result["seeds"] == 1 and result["devices"] == 1
  for k in ("epoch_s", "floor_s", "compile_s", "peak_memory_bytes"):
    assert result[k] > 0, k
  assert result["epoch_s"] == result["epoch_times_s"][0]
  assert result["xla_flags"] == os.environ.get("XLA_FLAGS", "")  # a run under other XLA flags says so


def test_floor_is_the_sum_of_count_times_unit_time(result):
  (counts,) = result["epoch_counts"]
  units = result["units"]
  assert set(units) == set(floor.UNITS)
  parts = {k: counts[k] * units[k]["per_iteration_s"] for k in floor.UNITS}
  np.testing.assert_allclose(result["floor_s"], sum(parts.values()), rtol=1e-12)
  for k in floor.UNITS:
    np.testing.assert_allclose(result["floor_parts_s"][k], parts[k], rtol=1e-12)
    assert units[k]["per_iteration_s"] == pytest.approx(np.median(units[k]["times_s"]) / units[k]["iterations"])
  np.testing.assert_allclose(result["epoch_over_floor"], result["epoch_s"] / result["floor_s"], rtol=1e-12)


def test_epoch_counts_follow_the_config(result):
  """The counts the floor multiplies: SAC updates from the schedule, env and eval steps from the
  config, model work from the fits the epoch actually ran."""
  (c,) = result["epoch_counts"]
  config = tiny_config("pointmaze", "lamps")
  epoch_length, per_step, interval = config.epoch_length, config.num_sac_updates_per_step, config.train_interval
  assert epoch_length % interval == 0
  assert c["sac_update"] == (epoch_length - (interval - 1)) * per_step  # no SAC update before the first fit
  assert c["env_step"] == epoch_length and c["eval_step"] == config.episode_length
  assert 1 <= c["model_epoch"] <= (epoch_length // interval) * config.num_epochs_train_model
  assert c["model_step"] >= c["model_epoch"]  # at least one minibatch per model epoch
  assert c["rollout_step"] == epoch_length // interval  # one rollout of length 1 per fit in epoch 0


@pytest.mark.parametrize("argv, needle", [
    (["--seeds", "0"], "--seeds values"),
    (["--epochs", "0"], "--epochs must be"),
    (["--set", "no_such_field=1"], "no_such_field"),
])
def test_iteration_time_rejects_bad_input(argv, needle, capsys, tmp_path):
  assert iteration_time.main(["--env", "halfcheetah", "--out", str(tmp_path)] + argv) == 2
  err = capsys.readouterr().err
  assert needle in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
  assert os.listdir(tmp_path) == []


def test_sac_update_ablations_time_the_parts_of_the_same_update(tmp_path):
  """``sac_critic`` is the update's own critic step (bitwise the critic parameters a full update
  makes from the same state and key); ``sac_polyak`` is the target step alone; every part is timed."""
  import jax
  config = tiny_config("pointmaze", sac_target_update_interval=1)
  state = lazyrl.init(config, jax.random.key(0), exploration("pointmaze"))
  fns = floor.unit_functions(config)
  key = jax.random.key(3)
  full = fns["sac_update"][0](state, state.sac, key)
  critic = fns["sac_critic"][0](state, state.sac, key)
  for a, b in zip(jax.tree.leaves(full.critic_params), jax.tree.leaves(critic.critic_params)):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  assert any(not np.array_equal(np.asarray(a), np.asarray(b)) for a, b in
             zip(jax.tree.leaves(state.sac.critic_params), jax.tree.leaves(critic.critic_params)))
  polyak = fns["sac_polyak"][0](state, critic, key)
  tau = config.sac_tau
  for t, p_, n in zip(jax.tree.leaves(critic.target_critic_params), jax.tree.leaves(critic.critic_params),
                      jax.tree.leaves(polyak.target_critic_params)):
    np.testing.assert_allclose(np.asarray(n), (1 - tau) * np.asarray(t) + tau * np.asarray(p_), rtol=1e-6, atol=1e-7)
  assert floor.main(["--env", "pointmaze", "--seeds", "2", "--reps", "1", "--units", *floor.SAC_PARTS,
                     "--out", str(tmp_path), "--tag", "parts"] + TINY_SET) == 0
  with open(tmp_path / "floor_pointmaze_lamps_2seeds_cpu_parts.json") as f:
    r = json.load(f)
  assert set(r["units"]) == set(floor.SAC_PARTS) and all(u["per_iteration_s"] > 0 for u in r["units"].values())


def test_floor_rejects_an_unknown_env(capsys):
  with pytest.raises(SystemExit) as e:
    floor.main(["--env", "nope"])
  assert e.value.code == 2 and "invalid choice: 'nope'" in capsys.readouterr().err


def test_mjx_solver_benchmark_compares_the_two_settings(tmp_path):
  """ant already uses Brax's fast MJX options, so both settings give the same trajectories."""
  import mjx_solver  # noqa: E402
  assert mjx_solver.main(["--envs", "ant", "--batch", "2", "--steps", "10", "--repeats", "1",
                          "--out", str(tmp_path)]) == 0
  res = json.load(open(tmp_path / "mjx_solver_cpu.json"))
  assert res["device"] == "cpu" and res["commit"] and res["fast_options"]["opt.iterations"] == 1
  brax, fast = res["rows"]
  assert (brax["mjx_solver"], fast["mjx_solver"]) == ("brax", "fast")
  assert brax["env_steps_per_s"] > 0 and fast["speedup_vs_brax"] > 0
  assert fast["mean_abs_reward_diff"] == 0.0 and fast["obs_rms_diff_last"] == 0.0 and fast["obs_rms"] > 0


def test_unit_flops_match_a_hand_count(tmp_path, capsys):
  """XLA's flop count of one branched-rollout step = rollout starts x (one ensemble member's
  forward + one actor forward), counted by hand for pointmaze's paper config (matmuls only, so
  XLA's count may exceed it by the elementwise work: within 3%)."""
  import unit_flops  # noqa: E402
  assert unit_flops.main(["--envs", "pointmaze", "--out", str(tmp_path)]) == 0
  rows = {r["unit"]: r for r in json.load(open(tmp_path / "unit_flops.json"))["rows"]}
  c = lazyrl.make_config("pointmaze", "lamps")
  obs, act, h, hs = 4, 2, c.model_hidden_size, c.sac_hidden_size
  member = 2 * ((obs + act) * h + (c.model_num_layers - 1) * h * h + h * 2 * (obs + 1))
  actor = 2 * (obs * hs + hs * hs + hs * act)
  starts = c.effective_model_rollouts_per_step * c.freq_train_model
  expected = starts * (member + actor) / 1e9
  assert expected <= rows["rollout_step"]["gflop"] <= 1.03 * expected
  assert rows["sac_update"]["gflop"] > 0 and "tflop_per_s" not in rows["sac_update"]
  (tmp_path / "bad.json").write_text("{}")
  assert unit_flops.main(["--iteration-json", str(tmp_path / "bad.json"), "--out", str(tmp_path)]) == 2
  assert "is not an iteration_time.py result" in capsys.readouterr().err


def test_compile_cache_benchmark_rejects_bad_seeds(capsys):
  import compile_cache  # noqa: E402
  with pytest.raises(SystemExit) as e:
    compile_cache.main(["--seeds", "0"])
  assert e.value.code == 2 and "--seeds must be >= 1" in capsys.readouterr().err


def test_iteration_time_records_an_out_of_memory_seed_count_and_goes_on(monkeypatch, tmp_path, capsys):
  """A seed count that does not fit the card is a row of the seeds table (``out_of_memory``), not a
  crash that loses the other seed counts; any other error still propagates."""
  import jax
  calls = []

  def fake_bench(config, seeds, exploration, epochs, warmup, devices, with_floor):
    calls.append((seeds, with_floor))
    if seeds == 20:
      raise jax.errors.JaxRuntimeError("RESOURCE_EXHAUSTED: Out of memory while trying to allocate 9.1GiB.")
    return {"seeds": seeds, "epoch_s": 1.0, "floor_s": None, "epoch_over_floor": None, "compile_s": 1.0,
            "peak_memory_bytes": 1, "devices": devices}

  monkeypatch.setattr(iteration_time, "bench", fake_bench)
  argv = ["--env", "halfcheetah", "--seeds", "1", "20", "5", "--floor-seeds", "5", "--exploration", "random",
          "--out", str(tmp_path)]
  assert iteration_time.main(argv) == 0
  assert calls == [(1, False), (20, False), (5, True)]
  with open(tmp_path / "iteration_halfcheetah_lamps_20seeds_cpu.json") as f:
    r = json.load(f)
  assert r["out_of_memory"] is True and r["epoch_s"] is None and "RESOURCE_EXHAUSTED" in r["error"]
  assert set(REQUIRED) <= set(r)
  assert sorted(os.listdir(tmp_path)) == [f"iteration_halfcheetah_lamps_{n}seeds_cpu.json" for n in (1, 20, 5)]

  def broken(*a):
    raise jax.errors.JaxRuntimeError("INTERNAL: something else")
  monkeypatch.setattr(iteration_time, "bench", broken)
  with pytest.raises(jax.errors.JaxRuntimeError, match="INTERNAL"):
    iteration_time.main(argv)


def test_iteration_time_keeps_the_epoch_when_only_the_floor_runs_out_of_memory(monkeypatch):
  """The floor's unit scans run beside the epoch's state; if they do not fit, the epoch's own time,
  compile time and peak memory are still the result (``floor_out_of_memory``), not lost."""
  import jax
  from lazyrl import config as cfg
  from lazyrl.run import runner

  class FakeCompiled:
    def __call__(self, states):
      return states, {"eval_return": np.zeros(1)}

  monkeypatch.setattr(runner, "init_seeds", lambda config, keys, exploration: {"x": np.zeros(1)})
  monkeypatch.setattr(runner, "compile_epoch", lambda config, states, mesh: FakeCompiled())
  monkeypatch.setattr(iteration_time.floor, "epoch_counts", lambda config, metrics: {})
  monkeypatch.setattr(iteration_time, "peak_memory", lambda devices: 123)

  def oom(config, states, reps):
    raise jax.errors.JaxRuntimeError("RESOURCE_EXHAUSTED: Out of memory while trying to allocate 20.12GiB")
  monkeypatch.setattr(iteration_time.floor, "measure_units", oom)
  config = cfg.make_config("pointmaze", "lamps")
  r = iteration_time.bench(config, 1, None, epochs=2, warmup=0, with_floor=True)
  assert r["floor_out_of_memory"] is True and "RESOURCE_EXHAUSTED" in r["floor_error"]
  assert r["epoch_s"] is not None and len(r["epoch_times_s"]) == 2 and r["peak_memory_bytes"] == 123
  assert r["floor_s"] is None and "out_of_memory" not in r

  def broken(config, states, reps):
    raise ValueError("a bug")
  monkeypatch.setattr(iteration_time.floor, "measure_units", broken)
  with pytest.raises(ValueError, match="a bug"):
    iteration_time.bench(config, 1, None, epochs=1, warmup=0, with_floor=True)


def _iteration_json(path, seeds, epoch_s, commit="c1", **extra):
  r = {"seeds": seeds, "epoch_s": epoch_s, "floor_s": None, "epoch_over_floor": None, "compile_s": 30.0,
       "peak_memory_bytes": int(4e9 * seeds), "device": "NVIDIA H100 80GB HBM3", "jax_version": "0",
       "commit": commit, "date": "2026-12-14", "overrides": []}
  r.update(extra)
  with open(path / f"iteration_ant_lamps_{seeds}seeds_h100.json", "w") as f:
    json.dump(r, f)


def test_seeds_scaling_table_ratios_out_of_memory_and_commits(tmp_path, capsys):
  import seeds_scaling
  _iteration_json(tmp_path, 1, 10.0)
  _iteration_json(tmp_path, 5, 20.0, floor_s=16.0, epoch_over_floor=1.25)
  _iteration_json(tmp_path, 20, None, out_of_memory=True, peak_memory_bytes=None)
  _iteration_json(tmp_path, 2, 11.0, commit="old", date="2026-12-01")
  assert seeds_scaling.main(["--env", "ant", "--device", "h100", "--results", str(tmp_path)]) == 0
  md = (tmp_path / "seeds_ant_lamps_h100.md").read_text()
  rows = [l for l in md.splitlines() if l.startswith("| ") and l[2].isdigit()]
  assert [r.split("|")[1].strip() for r in rows] == ["1", "5", "20"]  # the other commit's 2 seeds left out
  assert "| 5 | 20.00 | 2.00 | 4.00 | 16.00 | 1.25 | 30.0 | 20.0 GB |" in md
  assert "| 20 | out of memory |" in md and "iteration_ant_lamps_2seeds_h100.json (old)" in md
  assert (tmp_path / "seeds_ant_lamps_h100.png").stat().st_size > 0
  capsys.readouterr()
  (tmp_path / "iteration_ant_lamps_3seeds_h100.json").write_text("{not json")
  assert seeds_scaling.main(["--env", "ant", "--device", "h100", "--results", str(tmp_path)]) == 2
  err = capsys.readouterr().err
  assert "not valid JSON" in err and len(err.strip().splitlines()) == 1


def test_lamps_mm_floor_units_and_fit_benchmark(tmp_path):
  """LAMPS-MM's floor has the per-fit value targets (counted once per fit) and times its model
  step with the value term; ``mm_fit_time.py`` times both fits for exactly the asked model epochs."""
  import mm_fit_time  # noqa: E402
  mm_cfg, lamps_cfg = tiny_config("pointmaze", "lamps-mm"), tiny_config("pointmaze", "lamps")
  assert floor.default_units(mm_cfg) == floor.UNITS + ("mm_real_values",)
  assert floor.default_units(lamps_cfg) == floor.UNITS
  metrics = dict(model_fits=np.array([2.0]), model_minibatches=np.array([6.0]), model_epochs=np.array([3.0]),
                 sac_updates=np.array([10.0]), rollout_length=np.array([1.0]))
  assert floor.epoch_counts(mm_cfg, metrics)["mm_real_values"] == 2.0
  assert "mm_real_values" not in floor.epoch_counts(lamps_cfg, metrics)
  assert floor.main(["--env", "pointmaze", "--algo", "lamps-mm", "--seeds", "1", "--reps", "1", "--units",
                     "model_step", "mm_real_values", "--out", str(tmp_path), "--tag", "mm"] + TINY_SET) == 0
  r = json.load(open(tmp_path / "floor_pointmaze_lamps-mm_1seeds_cpu_mm.json"))
  assert set(r["units"]) == {"model_step", "mm_real_values"}
  assert mm_fit_time.main(["--env", "pointmaze", "--rows", "64", "--model-epochs", "2", "--reps", "1",
                           "--out", str(tmp_path)] + TINY_SET) == 0
  r = json.load(open(tmp_path / "mm_fit_pointmaze_cpu.json"))
  assert r["per_fit_value_targets"] and r["lamps"]["model_epochs"] == r["lamps_mm"]["model_epochs"] == 2
  assert r["mm_over_lamps"] == r["lamps_mm"]["fit_s"] / r["lamps"]["fit_s"] > 0
  assert mm_fit_time.main(["--env", "pointmaze", "--set", "mm_weight=0", "--out", str(tmp_path)]) == 2


def test_evaluation_benchmark_times_each_env_and_rejects_bad_input(tmp_path, capsys):
  import evaluation  # noqa: E402
  argv = ["--envs", "inverted_pendulum", "--seeds", "2", "--episodes", "2", "--repeats", "1",
          "--set", "episode_length=20", "--set", "sac_hidden_size=8", "--out", str(tmp_path)]
  assert evaluation.main(argv) == 0
  res = json.load(open(tmp_path / "evaluation_cpu.json"))
  (row,) = res["rows"]
  assert res["commit"] and res["config"]["overrides"] == {"episode_length": 20, "sac_hidden_size": 8}
  assert (row["env"], row["seeds"], row["episodes"], row["episode_length"]) == ("inverted_pendulum", 2, 2, 20)
  assert row["run_s"] > 0 and np.isfinite(row["mean_return"])
  for bad, needle in ((["--seeds", "0"], "must be >= 1"), (["--set", "nope=1"], "unknown config field 'nope'")):
    with pytest.raises(SystemExit) as e:
      evaluation.main(bad)
    assert e.value.code == 2 and needle in capsys.readouterr().err


def test_profile_summary_counts_busy_time_as_the_union_of_kernels():
  """profile_units.summarise: overlapping kernels count once, the gaps between them not at all."""
  import profile_units
  events = [dict(name="a", ts=0, dur=10), dict(name="b", ts=5, dur=10),   # busy [0, 15)
            dict(name="a", ts=20, dur=5), dict(name="c", ts=21, dur=2)]  # busy [20, 25)
  s = profile_units.summarise(events, iterations=2)
  assert s["kernels_per_iteration"] == 2.0
  assert s["busy_per_iteration_us"] == pytest.approx(10.0) and s["span_per_iteration_us"] == pytest.approx(12.5)
  assert s["gap_fraction"] == pytest.approx(1 - 20 / 25)
  top = {k["name"]: k for k in s["top_kernels"]}
  assert top["a"]["per_iteration"] == 1.0 and top["a"]["mean_us"] == pytest.approx(7.5)
  assert sum(k["share"] for k in s["top_kernels"]) == pytest.approx(1.0)


def test_run_time_estimate_interpolates_between_timed_epochs_and_sizes_the_rings():
  import run_time
  # epochs 0..3 timed at 0 and 2: 1, 2, 3, then 3 held beyond the last timed epoch
  assert run_time.estimate([0, 2], [1.0, 3.0], 4) == pytest.approx(1 + 2 + 3 + 3)
  cfg = tiny_config("pointmaze", "lamps")
  assert run_time.rows_at(cfg, 20, 2, 0, 10 ** 6) == 20
  assert run_time.rows_at(cfg, 20, 2, 3, 10 ** 6) == 20 + 2 * cfg.epoch_length * 3
  assert run_time.rows_at(cfg, 20, 2, 10 ** 6, 500) == 500  # a full ring


def test_run_time_writes_its_estimate(tmp_path):
  import run_time
  argv = ["--env", "pointmaze", "--seeds", "2", "--epochs-at", "0", "3", "--model-epochs-per-fit", "2",
          "--out", str(tmp_path), "--tag", "t"] + TINY_SET
  assert run_time.main(argv) == 0
  with open(tmp_path / "run_time_pointmaze_lamps_2seeds_cpu_t.json") as f:
    r = json.load(f)
  assert r["epochs_at"] == [0, 3] and r["model_epochs_per_fit"] == 2 and r["card"] == "cpu"
  assert r["run_min"] * 60 == pytest.approx(
      r["to_first_epoch_s"] + run_time.estimate([0, 3], [r["epoch_s"]["0"], r["epoch_s"]["3"]], r["num_epochs"]))
  assert r["to_first_epoch_s"] >= r["compile_s"] + r["init_s"]
  late = r["epoch_counts"]["3"]
  # every fit of epoch 3 ran exactly the pinned 2 model epochs over D's rows at that epoch
  cfg = tiny_config("pointmaze", "lamps")
  assert late["model_epoch"] == pytest.approx(2 * (cfg.epoch_length // cfg.train_interval))


def test_a_run_time_process_that_stops_early_does_not_hold_the_others(tmp_path, capsys):
  """Processes timing one after another wait for --sync-count of them; one that stops before its
  timing (here a config that does not validate) is counted, so the others go on."""
  import run_time
  sync = tmp_path / "sync"
  argv = ["--env", "pointmaze", "--sync-dir", str(sync), "--sync-count", "2", "--set", "ensemble_size=0"]
  assert run_time.main(argv) == 2
  stopped, = sync.glob("ready.*")
  stopped.rename(sync / "ready.stopped")  # as if another process: this one now times
  with run_time.synced_timing(str(sync), 2):  # the stopped one and this one: no wait
    assert (sync / "lock").exists()


@pytest.mark.parametrize("argv", [["--env", "pointmaze", "--seeds", "0"],
                                  ["--env", "pointmaze", "--model-epochs-per-fit", "0"]])
def test_run_time_rejects_bad_input(argv, capsys):
  import run_time
  assert run_time.main(argv) == 2
  assert "run_time.py: error:" in capsys.readouterr().err


def test_mbrl_lib_comparison_maps_its_settings_onto_the_mbpo_preset():
  """mbrl-lib 0.2.0's mbpo_halfcheetah values (its overrides, algorithm and dynamics-model yaml)
  land on lazyrl's fields; every shared field but the initial exploration equals lazyrl's preset."""
  import mbrl_lib_compare as mc
  settings = {
      "overrides.epoch_length": 1000, "overrides.num_elites": 5, "overrides.patience": 5,
      "overrides.model_lr": 0.001, "overrides.model_wd": 0.00001, "overrides.model_batch_size": 256,
      "overrides.validation_ratio": 0.2, "overrides.freq_train_model": 250,
      "overrides.effective_model_rollouts_per_step": 400, "overrides.rollout_schedule": [20, 150, 1, 1],
      "overrides.num_sac_updates_per_step": 10, "overrides.sac_updates_every_steps": 1,
      "overrides.num_epochs_to_retain_sac_buffer": 1, "overrides.sac_gamma": 0.99, "overrides.sac_tau": 0.005,
      "overrides.sac_alpha": 0.2, "overrides.sac_target_update_interval": 1,
      "overrides.sac_automatic_entropy_tuning": True, "overrides.sac_target_entropy": -1,
      "overrides.sac_hidden_size": 512, "overrides.sac_lr": 0.0003, "overrides.sac_batch_size": 256,
      "algorithm.initial_exploration_steps": 5000, "algorithm.real_data_ratio": 0.0,
      "algorithm.num_eval_episodes": 1, "dynamics_model.ensemble_size": 7, "dynamics_model.hid_size": 200,
      "dynamics_model.num_layers": 4}
  assert set(settings) == set(mc.SHARED_FIELDS)
  config = mc.lazyrl_config("halfcheetah", settings, "brax")
  preset = lazyrl.make_config("halfcheetah", "mbpo")
  for key, field in mc.SHARED_FIELDS.items():
    want = tuple(settings[key]) if isinstance(settings[key], list) else settings[key]
    assert getattr(config, field) == want, field
    if field != "initial_exploration_steps":
      assert getattr(preset, field) == want, field
  assert preset.initial_exploration_steps == 10_000 and config.mjx_solver == "brax"


def test_mbrl_lib_comparison_rejects_bad_input(capsys, tmp_path):
  import mbrl_lib_compare as mc
  assert mc.main(["--seeds", "0"]) == 2
  assert mc.main(["--mbrl-path", str(tmp_path / "nowhere")]) == 2
  err = capsys.readouterr().err
  assert "--seeds values must be >= 1" in err and "is not a folder" in err


def test_start_time_times_train_py_cold_then_warm(tmp_path):
  """start_time.py: two train.py processes sharing a new cache; the second finds the first's programs."""
  import start_time
  from engine_helpers import exploration_file
  ex = exploration_file(tmp_path, "pointmaze")
  argv = ["--env", "pointmaze", "--seeds", "1", "--runs", "2", "--exploration", ex, "--out", str(tmp_path),
          "--tag", "t"] + TINY_SET
  assert start_time.main(argv) == 0
  with open(tmp_path / "start_time_pointmaze_lamps_1seeds_cpu_t.json") as f:
    r = json.load(f)
  cold, warm = r["runs"]
  assert cold["cache"] == "cold" and warm["cache"] == "warm"
  for run in (cold, warm):
    assert 0 < run["to_first_epoch_s"] < run["process_s"] and run["epoch_wall_s"] > 0
  assert r["to_first_epoch_warm_s"] == warm["to_first_epoch_s"] < cold["to_first_epoch_s"]


def test_program_cache_benchmark_traces_then_reads_the_two_files(tmp_path):
  import program_cache as bench
  argv = ["--env", "pointmaze", "--seeds", "2", "--out", str(tmp_path)] + TINY_SET
  assert bench.main(argv) == 0
  with open(tmp_path / "program_cache_pointmaze_lamps_2seeds_cpu.json") as f:
    r = json.load(f)
  assert sorted(f.split("-")[0] for f in r["files"]) == ["epoch", "init"]
  assert set(r["traced"]) == set(r["from_files"]) == {"imports", "trace_init", "trace_epoch"}
  assert r["overrides"] == TINY_SET[1::2] and r["card"] == "cpu"


def test_program_cache_benchmark_rejects_bad_input(capsys):
  import program_cache as bench
  assert bench.main(["--env", "pointmaze", "--seeds", "0"]) == 2
  assert "program_cache.py: error:" in capsys.readouterr().err


def test_program_cache_benchmark_names_a_bad_env(capsys):
  import program_cache as bench
  assert bench.main(["--env", "nope"]) == 2
  assert "program_cache.py: error:" in capsys.readouterr().err
