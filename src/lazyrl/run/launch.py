"""What a training command trains: new runs or the runs of a folder to resume, their exploration
dataset ν and the :class:`lazyrl.run.runner.Run` objects that train them.

``scripts/train.py`` is a thin command line over this module; a program gets the same runs from
the same inputs::

    from lazyrl.run import launch
    plan = launch.new_runs("hopper", ["lamps", "mbpo-sysid"], range(3), {"patience": 3}, out="runs/cmp")
    plan = launch.resume_runs("runs/cmp")                    # or: continue them
    plan, exploration = launch.load_dataset(plan, "hopper")  # ν, and expert_size sized to it
    launch.train(plan, exploration, epochs=20)

(``python scripts/train.py --env hopper --algo lamps mbpo-sysid --seeds 3 --set patience=3
--exploration hopper --epochs 20 --out runs/cmp``.)

Several configs train interleaved in one process (:func:`lazyrl.run.runner.train_interleaved`),
each into ``out/ENV-ALGO``; a single config trains into ``out`` itself. Bad input raises
:class:`lazyrl.errors.LazyRLError` with one line naming the problem (and the ``train.py`` flag).
"""
from __future__ import annotations

import dataclasses
import os
import sys
from typing import Any, Mapping, Sequence

from lazyrl.config import Config, make_config, validate
from lazyrl.datasets.by_name import is_default_name, load_exploration
from lazyrl.datasets.format import Exploration, stack_seeds
from lazyrl.errors import LazyRLError
from lazyrl.run import runner


@dataclasses.dataclass(frozen=True)
class Launch:
  """The runs of one command: a config and a run directory each, and the seeds they share.

  ``out`` is the run directory of a single run, or the parent folder of interleaved runs.
  ``sized`` tells :func:`load_dataset` to size ``expert_size`` to the dataset (new runs whose
  overrides do not set it). ``shared_exploration``: every seed uses the one default dataset (rolled
  out with seed :data:`lazyrl.datasets.experts.DEFAULT_DATASET_SEED`) instead of its own.
  """

  configs: tuple[Config, ...]
  seeds: tuple[int, ...]
  out: str
  dirs: tuple[str, ...]
  resume: bool = False
  sized: bool = False
  recorded_epochs: int | None = None
  shared_exploration: bool = False

  @property
  def env(self) -> str:
    return self.configs[0].env

  @property
  def epochs(self) -> int:
    """The default run length: for runs to resume, the one they were started with (recorded in
    their ``config.json``); else the longest of the configs' paper run lengths."""
    if self.recorded_epochs is not None:
      return self.recorded_epochs
    return max(c.num_epochs for c in self.configs)

  @property
  def uses_exploration(self) -> bool:
    return any(c.uses_exploration for c in self.configs)


def new_runs(env: str, algos: Sequence[str] = ("lamps",), seeds: Sequence[int] = range(5),
             overrides: Mapping[str, Any] | None = None, out: str | None = None,
             shared_exploration: bool = False) -> Launch:
  """Fresh runs of ``algos`` on ``env`` (``make_config(env, algo, **overrides)`` each).

  ``out`` defaults to :func:`lazyrl.run.runner.default_out_dir`; with several algorithms each
  trains into ``out/ENV-ALGO``. ``shared_exploration``: one default dataset for every seed
  (:func:`load_dataset`).
  """
  algos, overrides, seeds = list(algos), dict(overrides or {}), tuple(int(s) for s in seeds)
  if not algos or not seeds:
    raise LazyRLError(f"a run needs at least one algorithm and one seed, got algos {algos} and seeds {list(seeds)}")
  if len(set(seeds)) != len(seeds):
    raise LazyRLError(f"the seeds list a seed twice: {list(seeds)}")
  if len(set(algos)) != len(algos):
    raise LazyRLError(f"--algo lists an algorithm twice: {' '.join(algos)}")
  configs = tuple(make_config(env, algo, **overrides) for algo in algos)
  given = out
  out = out or runner.default_out_dir(*configs)
  dirs = (out,) if len(configs) == 1 else tuple(os.path.join(out, f"{env}-{algo}") for algo in algos)
  if given and os.path.exists(given) and not os.path.isdir(given):
    raise LazyRLError(f"--out {given!r} exists and is not a directory")
  return Launch(configs, seeds, out, dirs, resume=False, sized="expert_size" not in overrides,
                shared_exploration=bool(shared_exploration))


def resume_runs(path: str, env: str | None = None) -> Launch:
  """The runs in ``path`` (a run directory, or a folder of runs) to continue from their checkpoints.

  They must share the env and the seeds (and match ``env`` when given). The launch's
  :attr:`Launch.epochs` is the run length they were started with (the longest, if they differ).
  """
  dirs = runner.run_dirs(path)
  records = [runner.read_run(d) for d in dirs]
  configs = tuple(r["config_obj"] for r in records)
  seeds = records[0]["seeds"]
  envs = {c.env for c in configs}
  if len(envs) > 1 or any(r["seeds"] != seeds for r in records):
    raise LazyRLError(f"the runs in {path} differ in env or seeds; resume them one by one")
  if env and env not in envs:
    raise LazyRLError(f"--env {env} conflicts with the run in {path} (env {configs[0].env})")
  out = dirs[0] if len(dirs) == 1 else path
  recorded = [int(r.get("epochs", r["config_obj"].num_epochs)) for r in records]
  # runs recorded before per-seed datasets used one shared dataset
  per_seed = [bool(r.get("exploration", {}).get("per_seed", False)) for r in records]
  return Launch(configs, tuple(int(s) for s in seeds), out, tuple(dirs), resume=True, sized=False,
                recorded_epochs=max(recorded), shared_exploration=not any(per_seed))


def expert_size_from_dataset(config: Config, exploration: Exploration) -> Config:
  """``config`` with ``expert_size`` grown to use a larger dataset whole.

  ν is the exploration data (docs/algorithm.md §1.5 step 4): a dataset larger than the preset's ν sets
  ``expert_size`` to its rows beyond the initial ones (e.g. ``pointmaze:50000``, the 50000-sample
  maze run of paper Fig. 4). A dataset no larger returns ``config`` itself (and ``lazyrl.init``
  says when it is too small).
  """
  extra = config.nu_size - config.expert_size  # the initial rows, where ν includes them
  n = len(exploration) - extra
  if n <= config.expert_size:
    return config
  print(f"lazyrl: expert_size={n} from the exploration dataset ({n + extra} transitions; preset "
        f"{config.expert_size}); set expert_size=N (train.py: --set expert_size=N) to use only its "
        f"first rows", file=sys.stderr)
  return validate(dataclasses.replace(config, expert_size=n))


def load_dataset(launch: Launch, source: str | os.PathLike | None = None) -> tuple[Launch, Exploration | None]:
  """Loads the exploration dataset of the runs that use one (``None`` if none does).

  ``source`` is a file or ``ENV[:SAMPLES]`` (:func:`lazyrl.datasets.by_name.load_exploration`;
  default: the env's shipped dataset). A default dataset is rolled out once per seed (seed ``s``
  uses the one rolled out with seed ``s``, each cached and checksummed, as every seeded run of the
  original code rolls out its own), unless ``launch.shared_exploration``; a file is shared by every
  seed. It is rolled out in the configs' physics (``backend`` and ``mjx_solver``). For a launch with ``sized``, every config
  using ν gets :func:`expert_size_from_dataset`; the launch returned holds the sized configs.
  """
  if not launch.uses_exploration:
    return launch, None
  physics = {(c.backend, c.mjx_solver) for c in launch.configs if c.uses_exploration}
  if len(physics) > 1:
    raise LazyRLError(f"the runs use exploration data in different physics ((backend, mjx_solver) "
                      f"{sorted(physics)}); launch them apart")
  backend, solver = physics.pop()
  name = os.fspath(source or launch.env)
  if not launch.shared_exploration and is_default_name(name):
    exploration = stack_seeds([load_exploration(name, env=launch.env, seed=s, mjx_solver=solver,
                                                backend=backend) for s in launch.seeds])
  else:
    exploration = load_exploration(name, env=launch.env, mjx_solver=solver, backend=backend)
  if launch.sized:
    configs = tuple(expert_size_from_dataset(c, exploration) if c.uses_exploration else c
                    for c in launch.configs)
    launch = dataclasses.replace(launch, configs=configs)
  return launch, exploration


LOCOMOTION = ("halfcheetah", "hopper", "walker2d", "ant", "humanoid")
SMALL_TASKS = ("inverted_pendulum", "inverted_double_pendulum", "reacher", "pusher")


def cpu_note(launch: Launch) -> str | None:
  """One line for a paper locomotion env when JAX has no accelerator (its default backend is the
  CPU): how long an epoch takes there, and the small tasks (:mod:`lazyrl.envs.small`) to try."""
  import jax  # pylint: disable=import-outside-toplevel
  if launch.env not in LOCOMOTION or jax.default_backend() != "cpu":
    return None
  return (f"lazyrl: JAX found no GPU: on a CPU one paper-config epoch takes minutes to half an hour per "
          f"seed (2-core CPU: halfcheetah 7.5 min, ant 30 min; benchmarks/README.md); a task that "
          f"learns in minutes on a CPU: --env {' / '.join(SMALL_TASKS)}")


def make_runs(launch: Launch, exploration: Exploration | None, overwrite: bool = False,
              devices: int | None = None, epochs: int | None = None, tensorboard: bool = True,
              step_progress: bool = False, stop_on_nonfinite: bool = False) -> list[runner.Run]:
  """A :class:`lazyrl.run.runner.Run` per config, ready to step (fresh, or restored if resuming).

  ``epochs`` is the run length recorded in each run's ``config.json`` (default: for new runs the
  config's, for resumed ones the recorded one); the other arguments are :class:`runner.Run`'s.
  """
  return [runner.Run(c, launch.seeds, exploration if c.uses_exploration else None, d,
                     resume=launch.resume, overwrite=overwrite, devices=devices,
                     epochs=epochs if epochs is not None or launch.resume else launch.epochs,
                     tensorboard=tensorboard, step_progress=step_progress,
                     stop_on_nonfinite=stop_on_nonfinite)
          for c, d in zip(launch.configs, launch.dirs)]


def train(launch: Launch, exploration: Exploration | None, epochs: int | None = None,
          overwrite: bool = False, devices: int | None = None, progress: bool = True,
          checkpoint_every: int = 1, budget_s: float | None = None, tensorboard: bool = True,
          step_progress: bool | None = None, stop_on_nonfinite: bool = False) -> bool:
  """Trains the launch's runs to ``epochs`` (default :attr:`Launch.epochs`: for resumed runs the
  length they were started with; another ``epochs`` becomes their recorded length, with a line on
  stderr), interleaved when several; the epochs are compiled first (a line on stderr before and
  after). True when every run reached it (see :func:`lazyrl.run.runner.train_interleaved` for
  ``budget_s``, ``progress`` and the exception a frozen seed raises at the end).
  ``tensorboard``: TensorBoard events in each run's ``tb/``; ``step_progress`` (default:
  ``progress``): the bar moves within an epoch; ``stop_on_nonfinite``: a NaN / inf stops the run at
  once instead of freezing its seed.
  """
  if launch.resume and epochs is not None and epochs != launch.epochs:
    print(f"lazyrl: --epochs {epochs} changes the run length of {launch.out} from the {launch.epochs} "
          f"epochs it was started with (recorded in its config.json)", file=sys.stderr, flush=True)
  target = launch.epochs if epochs is None else epochs
  runs = make_runs(launch, exploration, overwrite=overwrite, devices=devices, epochs=target,
                   tensorboard=tensorboard, step_progress=progress if step_progress is None else step_progress,
                   stop_on_nonfinite=stop_on_nonfinite)
  return runner.train_interleaved(runs, target, progress=progress, checkpoint_every=checkpoint_every,
                                  budget_s=budget_s, precompile=True)
