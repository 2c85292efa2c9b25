#!/usr/bin/env python
"""One MBPO epoch of mbrl-lib 0.2.0 and of lazyrl on the same settings, in one script.

    python benchmarks/mbrl_lib_compare.py --env halfcheetah --mbrl-path .site-mbrl
    python benchmarks/mbrl_lib_compare.py --env halfcheetah --mbrl-path .site-mbrl --seeds 1 5 \\
        --solvers brax fast

mbrl-lib runs its own ``algorithm=mbpo overrides=mbpo_<env>`` configuration (Hydra, from the
``mbrl/examples/conf`` it ships) on gymnasium's MuJoCo env, for one epoch
(``overrides.num_steps=epoch_length``), with timers around its SAC updates, model training,
model rollouts and evaluation. lazyrl runs the epoch of ``make_config(env, "mbpo")`` with every
field that mbrl-lib's configuration also sets taken from it (the JSON's ``settings`` lists each
pair; ``initial_exploration_steps`` too, so that both fit the model on the same amount of data),
vmapped over each of ``--seeds``, once per MJX solver of ``--solvers`` (``brax``: each env's own
MJX solver, the headline, as mbrl-lib steps MuJoCo's own solver; ``fast``: Brax's ant options).
Each part runs in a subprocess of its own (PyTorch and JAX each take the GPU's memory their way);
the parent writes one JSON, ``results/mbrl_lib_<env>_<card>.json``, with each part's epoch time,
its breakdown, and the per-seed ratio ``mbrl-lib epoch / (lazyrl epoch / seeds)``.

``--mbrl-path`` is a folder holding mbrl-lib 0.2.0 and what it needs beside the image's torch
(installed from wheels with ``pip install --target``); it is put first on mbrl-lib's
``PYTHONPATH`` only.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
GYM_NAMES = {"halfcheetah": "HalfCheetah-v5", "hopper": "Hopper-v5", "walker2d": "Walker2d-v5",
             "ant": "Ant-v5", "humanoid": "Humanoid-v5"}
# mbrl-lib configuration key -> lazyrl Config field (the overrides group, then the algorithm group)
SHARED_FIELDS = {
    "overrides.epoch_length": "epoch_length", "overrides.num_elites": "num_elites",
    "overrides.patience": "patience", "overrides.model_lr": "model_lr", "overrides.model_wd": "model_wd",
    "overrides.model_batch_size": "model_batch_size", "overrides.validation_ratio": "validation_ratio",
    "overrides.freq_train_model": "freq_train_model",
    "overrides.effective_model_rollouts_per_step": "effective_model_rollouts_per_step",
    "overrides.rollout_schedule": "rollout_schedule",
    "overrides.num_sac_updates_per_step": "num_sac_updates_per_step",
    "overrides.sac_updates_every_steps": "sac_updates_every_steps",
    "overrides.num_epochs_to_retain_sac_buffer": "num_epochs_to_retain_sac_buffer",
    "overrides.sac_gamma": "sac_gamma", "overrides.sac_tau": "sac_tau", "overrides.sac_alpha": "sac_alpha",
    "overrides.sac_target_update_interval": "sac_target_update_interval",
    "overrides.sac_automatic_entropy_tuning": "sac_automatic_entropy_tuning",
    "overrides.sac_target_entropy": "sac_target_entropy", "overrides.sac_hidden_size": "sac_hidden_size",
    "overrides.sac_lr": "sac_lr", "overrides.sac_batch_size": "sac_batch_size",
    "algorithm.initial_exploration_steps": "initial_exploration_steps",
    "algorithm.real_data_ratio": "real_data_ratio", "algorithm.num_eval_episodes": "num_eval_episodes",
    "dynamics_model.ensemble_size": "ensemble_size", "dynamics_model.hid_size": "model_hidden_size",
    "dynamics_model.num_layers": "model_num_layers",
}


def gym_box(low, high, shape):
  """gymnasium's Box from the lists mbrl-lib's ``complete_agent_cfg`` writes into the config."""
  import gymnasium
  import numpy as np
  return gymnasium.spaces.Box(np.asarray(low, np.float32), np.asarray(high, np.float32), tuple(shape), np.float32)


def mbrl_config(env: str, device: str):
  """mbrl-lib's composed configuration of one MBPO epoch on ``env``."""
  import mbrl
  from hydra import compose, initialize_config_dir
  import shutil
  import tempfile
  # The wheel ships main.yaml, whose defaults name action_optimizer/cem, without that group (it
  # is PETS's planner; MBPO never reads it): compose from a copy that has an empty one.
  with tempfile.TemporaryDirectory(prefix="mbrl-conf-") as tmp:
    conf = os.path.join(tmp, "conf")
    shutil.copytree(os.path.join(os.path.dirname(mbrl.__file__), "examples", "conf"), conf)
    os.makedirs(os.path.join(conf, "action_optimizer"), exist_ok=True)
    cem = os.path.join(conf, "action_optimizer", "cem.yaml")
    if not os.path.exists(cem):
      with open(cem, "w") as f:
        f.write("# placeholder: MBPO does not use an action optimizer\n")
    with initialize_config_dir(config_dir=conf, version_base="1.1"):  # its `@package _group_` headers
      cfg = compose("main", overrides=["algorithm=mbpo", f"overrides=mbpo_{env}",
                                       f"overrides.env=gym___{GYM_NAMES[env]}", f"device={device}", "seed=0",
                                       # its mbpo.yaml names gym's Box; 0.2.0's code runs on gymnasium
                                       f"algorithm.agent.action_space._target_={__name__}.gym_box",
                                       # the model instantiates its own activation (Hydra 1.0's way)
                                       "+dynamics_model._recursive_=false"])
  cfg.overrides.num_steps = cfg.overrides.epoch_length  # one epoch after the initial exploration
  return cfg


def settings_of(cfg) -> dict:
  """The values of ``SHARED_FIELDS`` in mbrl-lib's configuration."""
  from omegaconf import OmegaConf
  out = {}
  for key in SHARED_FIELDS:
    node = cfg
    for part in key.split("."):
      node = node[part]
    out[key] = OmegaConf.to_container(node) if OmegaConf.is_config(node) else node
  return out


def run_mbrl(env: str) -> dict:
  """mbrl-lib's epoch with timers around its parts (seconds)."""
  import tempfile
  import numpy as np
  import torch
  import mbrl.algorithms.mbpo as mbpo
  import mbrl.third_party.pytorch_sac_pranz24.sac as sac
  import mbrl.util.common as common
  import mbrl.util.env

  device = "cuda:0" if torch.cuda.is_available() else "cpu"
  cfg = mbrl_config(env, device)
  parts = {"sac_updates": 0.0, "model_training": 0.0, "model_rollouts": 0.0, "evaluation": 0.0}
  counts = {"sac_updates": 0, "model_trainings": 0}
  marks = {}

  def timed(name, fn, count=None):
    def wrapper(*args, **kwargs):
      t0 = time.perf_counter()
      out = fn(*args, **kwargs)
      if device.startswith("cuda"):
        torch.cuda.synchronize()
      parts[name] += time.perf_counter() - t0
      if count:
        counts[count] += 1
      return out
    return wrapper

  explore = common.rollout_agent_trajectories

  def explore_then_mark(*args, **kwargs):
    out = explore(*args, **kwargs)
    marks["epoch_start"] = time.perf_counter()
    return out

  common.rollout_agent_trajectories = explore_then_mark
  common.train_model_and_save_model_and_data = timed(
      "model_training", common.train_model_and_save_model_and_data, "model_trainings")
  mbpo.rollout_model_and_populate_sac_buffer = timed("model_rollouts", mbpo.rollout_model_and_populate_sac_buffer)
  mbpo.evaluate = timed("evaluation", mbpo.evaluate)
  sac.SAC.update_parameters = timed("sac_updates", sac.SAC.update_parameters, "sac_updates")
  env_, term_fn, _ = mbrl.util.env.EnvHandler.make_env(cfg)
  test_env, *_ = mbrl.util.env.EnvHandler.make_env(cfg)
  np.random.seed(cfg.seed)
  torch.manual_seed(cfg.seed)
  t0 = time.perf_counter()
  with tempfile.TemporaryDirectory() as work_dir:
    mbpo.train(env_, test_env, term_fn, cfg, silent=True, work_dir=work_dir)
  end = time.perf_counter()
  epoch_s = end - marks["epoch_start"]
  return {"epoch_s": epoch_s, "before_epoch_s": marks["epoch_start"] - t0, "parts_s": parts,
          "counts": counts, "sac_update_ms": 1e3 * parts["sac_updates"] / max(counts["sac_updates"], 1),
          "device": torch.cuda.get_device_name(0) if device.startswith("cuda") else "cpu",
          "torch_version": torch.__version__, "settings": settings_of(cfg)}


def lazyrl_config(env: str, settings: dict, solver: str):
  """lazyrl's MBPO config of ``env`` with mbrl-lib's values of the shared fields."""
  from lazyrl import config as cfg
  values = {SHARED_FIELDS[k]: (tuple(v) if isinstance(v, list) else v) for k, v in settings.items()}
  return cfg.make_config(env, "mbpo", mjx_solver=solver, **values)


def run_lazyrl(env: str, settings: dict, seeds: int, solver: str) -> dict:
  import iteration_time
  config = lazyrl_config(env, settings, solver)
  r = iteration_time.bench(config, seeds, None, epochs=1, warmup=0, with_floor=False)
  r["config"] = config.to_dict()
  return r


def child(args) -> int:
  if args.part == "mbrl-lib":
    out = run_mbrl(args.env)
  else:
    out = run_lazyrl(args.env, json.loads(args.settings), args.child_seeds, args.solver)
  with open(args.child_out, "w") as f:
    json.dump(out, f)
  return 0


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--env", default="halfcheetah", choices=sorted(GYM_NAMES))
  p.add_argument("--seeds", type=int, nargs="+", default=[1, 5], help="lazyrl's seed counts (default 1 5)")
  p.add_argument("--solvers", nargs="+", default=["brax"], choices=["brax", "fast"],
                 help="lazyrl's MJX solvers (default brax, the headline)")
  p.add_argument("--mbrl-path", default="", help="folder with mbrl-lib and its dependencies (pip --target)")
  p.add_argument("--out", default=os.path.join(HERE, "results"))
  p.add_argument("--tag", default="")
  p.add_argument("--part", choices=["mbrl-lib", "lazyrl"], help=argparse.SUPPRESS)
  p.add_argument("--settings", help=argparse.SUPPRESS)
  p.add_argument("--child-seeds", type=int, help=argparse.SUPPRESS)
  p.add_argument("--solver", help=argparse.SUPPRESS)
  p.add_argument("--child-out", help=argparse.SUPPRESS)
  args = p.parse_args(argv)
  if args.part:
    return child(args)
  if any(s < 1 for s in args.seeds):
    print("mbrl_lib_compare.py: error: --seeds values must be >= 1", file=sys.stderr)
    return 2
  if args.mbrl_path and not os.path.isdir(args.mbrl_path):
    print(f"mbrl_lib_compare.py: error: --mbrl-path {args.mbrl_path!r} is not a folder", file=sys.stderr)
    return 2
  import tempfile
  from common import commit, write_result
  tmp = tempfile.mkdtemp(prefix="mbrl-compare-")

  def part(name: str, extra: list[str], env_path: str | None = None) -> dict:
    out = os.path.join(tmp, f"{name}.json")
    env = dict(os.environ)
    if env_path is not None:
      env["PYTHONPATH"] = env_path + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    cmd = [sys.executable, os.path.abspath(__file__), "--env", args.env, "--child-out", out] + extra
    print(f"[compare] {name}: {' '.join(cmd[2:])}", file=sys.stderr, flush=True)
    subprocess.run(cmd, env=env, check=True)
    with open(out) as f:
      return json.load(f)

  mbrl_part = part("mbrl-lib", ["--part", "mbrl-lib"], os.path.abspath(args.mbrl_path) if args.mbrl_path else None)
  print(f"[compare] mbrl-lib epoch {mbrl_part['epoch_s']:.1f}s", file=sys.stderr, flush=True)
  lazy = []
  for solver in args.solvers:
    for seeds in args.seeds:
      r = part(f"lazyrl-{solver}-{seeds}", ["--part", "lazyrl", "--settings", json.dumps(mbrl_part["settings"]),
                                              "--child-seeds", str(seeds), "--solver", solver])
      r.update(mjx_solver=solver, per_seed_ratio=mbrl_part["epoch_s"] / (r["epoch_s"] / seeds))
      lazy.append(r)
      print(f"[compare] lazyrl {solver} solver, {seeds} seeds: epoch {r['epoch_s']:.2f}s, per seed "
            f"{r['per_seed_ratio']:.1f}x mbrl-lib", file=sys.stderr, flush=True)
  result = {"env": args.env, "mbrl_lib": mbrl_part, "lazyrl": lazy, "commit": commit(),
            "date": datetime.date.today().isoformat(), "card": mbrl_part["device"]}
  card = mbrl_part["device"].split()[1].lower() if len(mbrl_part["device"].split()) > 1 else "cpu"
  path = write_result(args.out, f"mbrl_lib_{args.env}_{card}{('_' + args.tag) if args.tag else ''}.json", result)
  print(json.dumps({"path": path, "mbrl_lib_epoch_s": mbrl_part["epoch_s"],
                    "lazyrl": [{k: r[k] for k in ("mjx_solver", "seeds", "epoch_s", "per_seed_ratio")} for r in lazy]}))
  return 0


if __name__ == "__main__":
  sys.path.insert(0, HERE)
  sys.exit(main())
