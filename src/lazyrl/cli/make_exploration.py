"""Make an exploration dataset ν (paper §3, docs/algorithm.md §1.5 step 4), training its expert if needed.

  python scripts/make_exploration.py --env ant --out ant.npz                 # train, then collect
  python scripts/make_exploration.py --env ant --expert shipped --out ant.npz # the packaged expert
  python scripts/make_exploration.py --env ant --expert DIR --samples 11000 --seed 3 --out ant.npz
  python scripts/make_exploration.py --env ant --train-only --expert-out experts/ant --minutes 5
  python scripts/make_exploration.py --env ant --train-only --init-from shipped --expert-out OUT --minutes 5
  python scripts/make_exploration.py --env ant --check ant.npz               # validate a dataset
  python scripts/make_exploration.py --env pointmaze --out maze.npz          # D4RL-style maze data

Experts are trained with Brax's PPO or SAC (``brax.training.agents.ppo``/``.sac``, ``--trainer``) on
lazyrl's env (MJX backend, lazyrl's observation truncation, episode_length 1000, action_repeat 1).
Bad input (unknown env, bad flag value, corrupted or truncated expert/dataset, a dataset of another
env or layout, an existing output without --overwrite) prints one line and exits with code 2;
nothing is overwritten.
"""
from __future__ import annotations

import json
import os
import shlex
import sys
import time


class UsageError(Exception):
  pass


def parse_args(argv):
  from lazyrl.run.cli import ArgumentParser, int_at_least, positive_float  # pylint: disable=import-outside-toplevel
  p = ArgumentParser(prog="make_exploration.py", description=__doc__.split("\n\n")[0])
  p.add_argument("--env", required=True, help="env name (halfcheetah, hopper, walker2d, ant, humanoid, pointmaze)")
  p.add_argument("--expert", help="expert folder (or its expert.json) to use instead of training; "
                 "'shipped' for the packaged expert")
  p.add_argument("--samples", type=int_at_least("--samples", 1), default=None,
                 help="transitions to collect (default 1000 + expert_size: 11000, humanoid 51000)")
  p.add_argument("--seed", type=int_at_least("--seed", 0, below=2**32), default=0, help="seed of training and of the rollout (default 0)")
  p.add_argument("--out", help="dataset file to write (.npz)")
  p.add_argument("--overwrite", action="store_true", help="replace an existing --out / --expert-out")
  p.add_argument("--expert-out", help="folder to save a trained expert in (default experts/<env>)")
  p.add_argument("--train-only", action="store_true", help="train and save the expert, collect nothing")
  p.add_argument("--init-from", metavar="EXPERT", default=None,
                 help="continue the PPO training of this expert (folder, or 'shipped'): its policy, "
                      "observation normaliser and kept value function (ppo_resume.msgpack; else a fresh "
                      "one) start the training")
  p.add_argument("--minutes", type=positive_float("--minutes"), default=None,
                 help="wall-clock training budget (stops at the first evaluation that would overrun it)")
  p.add_argument("--timesteps", type=int_at_least("--timesteps", 1), default=None,
                 help="maximum training env steps (default: the env's preset, PPO 50M, SAC 6.5M)")
  p.add_argument("--num-envs", type=int_at_least("--num-envs", 1), default=None, help="parallel training envs (preset by env)")
  p.add_argument("--trainer", default=None,
                 help="Brax trainer: ppo (brax.training.agents.ppo) or sac (brax.training.agents.sac); "
                      "default: the env's (expert_training.DEFAULT_TRAINER: sac for hopper and walker2d, else ppo)")
  p.add_argument("--ppo-overrides", metavar="JSON", default=None,
                 help='JSON object of brax ppo.train arguments to override, e.g. \'{"num_envs": 1024}\'')
  p.add_argument("--sac-overrides", metavar="JSON", default=None,
                 help='JSON object of brax sac.train arguments to override, e.g. \'{"num_envs": 32, '
                      '"batch_size": 256, "grad_updates_per_step": 16}\' (the CPU setting)')
  p.add_argument("--epoch-steps", type=int_at_least("--epoch-steps", 1), default=None,
                 help="env steps between evaluations/checkpoints (default: 5 PPO iterations; SAC 25000)")
  p.add_argument("--eval-episodes", type=int_at_least("--eval-episodes", 1), default=None,
                 help="evaluation episodes, >= 10 (default 128 after training, 10 for --expert)")
  p.add_argument("--backend", default="mjx", help="Brax backend (default mjx, what lazyrl trains on)")
  p.add_argument("--mjx-solver", default="brax",
                 help="constraint solver of the env the expert trains in: brax (default, the env lazyrl "
                      "trains on) or fast (Config.mjx_solver='fast', 4-9x faster PPO on halfcheetah/hopper/"
                      "walker2d); datasets are always rolled out in the default env")
  p.add_argument("--check", metavar="FILE", help="validate a dataset file for --env, print its metadata, exit")
  return p.parse_args(argv)


def _check_new_file(path: str, overwrite: bool, what: str) -> None:
  if os.path.isdir(path):
    raise UsageError(f"{what} {path!r} is a directory")
  if os.path.exists(path) and not overwrite:
    raise UsageError(f"{what} {path!r} exists; pass --overwrite to replace it")
  parent = os.path.dirname(os.path.abspath(path))
  if os.path.exists(parent) and not os.path.isdir(parent):
    raise UsageError(f"{what} {path!r}: {parent!r} is not a directory")


def _trainer_overrides(args, trainer: str) -> dict | None:
  """The --ppo-overrides / --sac-overrides JSON of ``trainer`` (checked against its ``train``
  signature) plus --num-envs."""
  import inspect  # pylint: disable=import-outside-toplevel
  import importlib  # pylint: disable=import-outside-toplevel
  from lazyrl.datasets.expert_training import TRAINERS  # pylint: disable=import-outside-toplevel
  for other in TRAINERS:
    if other != trainer and getattr(args, f"{other}_overrides"):
      raise UsageError(f"--{other}-overrides applies to --trainer {other}, not {trainer}")
  raw, flag, out = getattr(args, f"{trainer}_overrides"), f"--{trainer}-overrides", {}
  if raw:
    try:
      out = json.loads(raw)
    except json.JSONDecodeError:
      raise UsageError(f"{flag} is not valid JSON: {raw!r}") from None
    if not isinstance(out, dict):
      raise UsageError(f"{flag} must be a JSON object")
    train = importlib.import_module(f"brax.training.agents.{trainer}.train").train
    allowed = set(inspect.signature(train).parameters) - {
        "environment", "progress_fn", "policy_params_fn", "seed", "num_evals", "eval_env",
        "num_eval_envs", "deterministic_eval", "network_factory", "wrap_env_fn",
        "randomization_fn", "episode_length", "action_repeat", "wrap_env", "checkpoint_logdir",
        "restore_checkpoint_path", "save_checkpoint_path", "restore_params", "restore_value_fn"}
    bad = sorted(set(out) - allowed)
    if bad:
      raise UsageError(f"{flag}: unknown or fixed {trainer}.train arguments {bad}")
  if args.num_envs:
    out["num_envs"] = args.num_envs
  return out or None


def _summary(meta: dict) -> str:
  keys = ("env", "observation_layout", "count", "seed", "expert_return", "dataset_mean_episode_return",
          "source", "checksum")
  return json.dumps({k: meta.get(k) for k in keys if k in meta})


def main(argv=None) -> int:
  args = parse_args(sys.argv[1:] if argv is None else argv)
  from lazyrl.envs import registry  # noqa: E402  pylint: disable=import-outside-toplevel
  from lazyrl.errors import LazyRLError  # pylint: disable=import-outside-toplevel

  try:
    if args.env not in registry.env_names():
      raise UsageError(f"unknown env {args.env!r}; valid choices: {', '.join(registry.env_names())}")
    spec = registry.get_env_spec(args.env)
    if args.backend not in spec.backends:
      raise UsageError(f"backend {args.backend!r} is not available for env {args.env!r}; valid "
                       f"choices: {', '.join(spec.backends)}")
    if args.eval_episodes is not None and args.eval_episodes < 10:
      raise UsageError(f"--eval-episodes must be >= 10, got {args.eval_episodes}")
    try:
      registry.check_mjx_solver(args.mjx_solver, args.backend)
    except LazyRLError as e:
      raise UsageError(f"--mjx-solver: {e}") from None
    from lazyrl.datasets import format as exploration  # pylint: disable=import-outside-toplevel

    if args.check:
      _, meta = exploration.read_exploration_file(args.check, args.env)
      print(_summary(meta))
      return 0

    if args.env == "pointmaze":
      return _pointmaze(args, exploration)

    from lazyrl.datasets import expert_training, experts  # pylint: disable=import-outside-toplevel

    if args.env not in experts.EXPERT_ENVS:
      raise UsageError(f"env {args.env!r} has no expert recipe; choices: {', '.join(experts.EXPERT_ENVS)}")
    training = args.expert is None
    if not training and (args.train_only or args.expert_out or args.init_from or args.minutes or args.timesteps
                         or args.num_envs or args.ppo_overrides or args.sac_overrides
                         or args.epoch_steps or args.trainer or args.mjx_solver != "brax"):
      raise UsageError("--train-only/--expert-out/--init-from/--minutes/--timesteps/--num-envs/--trainer/"
                       "--ppo-overrides/--sac-overrides/--epoch-steps/--mjx-solver only apply when "
                       "training (without --expert)")
    trainer = args.trainer or expert_training.DEFAULT_TRAINER.get(args.env, "ppo")
    if trainer not in expert_training.TRAINERS:
      raise UsageError(f"unknown --trainer {trainer!r}; valid choices: {', '.join(expert_training.TRAINERS)}")
    overrides = _trainer_overrides(args, trainer) if training else None
    init_from = None
    if args.init_from:
      if trainer != "ppo":
        raise UsageError(f"--init-from continues PPO trainings only; --trainer is {trainer}")
      init_from = experts.load_expert(args.env if args.init_from == "shipped" else args.init_from,
                                      env=args.env)
    if args.train_only and args.out:
      raise UsageError("--train-only collects no dataset; drop --out")
    if not args.train_only and not args.out:
      raise UsageError("--out FILE is required (or pass --train-only)")
    if args.out:
      _check_new_file(args.out, args.overwrite, "--out")
    expert_out = None
    if training:
      expert_out = args.expert_out or os.path.join("experts", args.env)
      if os.path.exists(expert_out) and not os.path.isdir(expert_out):
        raise UsageError(f"--expert-out {expert_out!r} is not a directory")
      if os.path.exists(os.path.join(expert_out, experts.DESCRIPTION_FILE)) and not args.overwrite:
        raise UsageError(f"--expert-out {expert_out!r} already holds an expert; pass --overwrite "
                         "to replace it")

    if training:
      command = "python scripts/make_exploration.py " + " ".join(shlex.quote(a) for a in
                                                                  (sys.argv[1:] if argv is None else argv))
      saved = {}

      def checkpoint(params, desc):
        saved["sha"] = experts.save_expert(expert_out, params, desc)

      t0 = time.time()
      params, desc = expert_training.train_expert(
          args.env, seed=args.seed, minutes=args.minutes, num_timesteps=args.timesteps,
          backend=args.backend, overrides=overrides, eval_episodes=args.eval_episodes or 128,
          epoch_steps=args.epoch_steps, checkpoint_fn=checkpoint, command=command,
          mjx_solver=args.mjx_solver, trainer=trainer, init_from=init_from)
      experts.save_expert(expert_out, params, desc)
      ev = desc["evaluation"]
      print(f"expert {args.env}: return {ev['return_mean']:.1f} ± {ev['return_std']:.1f} over "
            f"{ev['episodes']} episodes (deterministic), {desc['training']['steps']} steps, "
            f"{(time.time() - t0) / 60:.2f} min on {desc['training']['device']}; saved to {expert_out}",
            flush=True)
      if args.train_only:
        return 0
      expert = experts.load_expert(expert_out, env=args.env)
    else:
      src = args.env if args.expert == "shipped" else args.expert
      expert = experts.load_expert(src, env=args.env)
      ev = experts.evaluate(expert, episodes=args.eval_episodes or 10, seed=args.seed,
                            backend=args.backend)
      print(f"expert {args.env} ({expert.path}): return {ev['return_mean']:.1f} ± "
            f"{ev['return_std']:.1f} over {ev['episodes']} episodes (deterministic)", flush=True)
      expert = experts.Expert(env=expert.env, description=dict(expert.description, evaluation=ev),
                              params=expert.params, checksum=expert.checksum, path=expert.path)

    arrays, meta = experts.make_dataset(expert, args.samples, seed=args.seed, backend=args.backend)
    _check_new_file(args.out, args.overwrite, "--out")  # again: it may have appeared meanwhile
    exploration.save_exploration(args.out, arrays, meta)
    print(f"dataset {args.out}: {meta['samples']} transitions, mean episode return "
          f"{meta['dataset_mean_episode_return']:.1f} over {meta['dataset_episodes']} episodes "
          f"(stochastic expert), seed {args.seed}", flush=True)
    return 0
  except (UsageError, LazyRLError) as e:
    print(f"make_exploration.py: error: {e}", file=sys.stderr)
    return 2


def _pointmaze(args, exploration) -> int:
  if (args.expert or args.train_only or args.expert_out or args.init_from or args.minutes or args.timesteps
      or args.num_envs or args.trainer or args.ppo_overrides or args.sac_overrides):
    raise UsageError("pointmaze has no expert: its dataset comes from lazyrl.datasets.maze_waypoints; drop "
                     "--expert/--train-only/--expert-out/--init-from/--minutes/--timesteps/--num-envs/--trainer/"
                     "--ppo-overrides/--sac-overrides")
  if not args.out:
    raise UsageError("--out FILE is required")
  _check_new_file(args.out, args.overwrite, "--out")
  from lazyrl.datasets import maze_waypoints  # pylint: disable=import-outside-toplevel
  samples = args.samples or getattr(maze_waypoints, "DEFAULT_SAMPLES", 10000)
  arrays, meta = maze_waypoints.make_dataset(samples, args.seed)
  meta = dict(meta)
  meta.setdefault("env", "pointmaze")
  meta.setdefault("seed", args.seed)
  _check_new_file(args.out, args.overwrite, "--out")
  exploration.save_exploration(args.out, arrays, meta)
  print(f"dataset {args.out}: {len(arrays['observations'])} transitions (pointmaze), seed {args.seed}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
