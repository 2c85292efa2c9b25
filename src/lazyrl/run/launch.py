"""What a training command trains: new runs or the runs of a folder to resume, their exploration
dataset ν, and :func:`train`, the one entry point that trains them.

``scripts/train.py`` is a thin command line over this module; a program gets the same runs from
the same inputs::

    from lazyrl.run import launch
    from lazyrl.run.options import RunOptions
    plan = launch.new_runs("hopper", ["lamps", "mbpo-sysid"], range(3), {"patience": 3}, out="runs/cmp")
    plan = launch.resume_runs("runs/cmp")                    # or: continue them
    plan, exploration = launch.load_dataset(plan, "hopper")  # ν, and expert_size sized to it
    launch.train(plan, exploration, epochs=20, options=RunOptions(budget_minutes=60))

(``python scripts/train.py --env hopper --algo lamps mbpo-sysid --seeds 3 --set patience=3
--exploration hopper --epochs 20 --budget-minutes 60 --out runs/cmp``.) :func:`config_runs` gives
the runs of configs a program made itself.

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
from lazyrl.run import program_cache, rundir, runner
from lazyrl.run.options import RunOptions
from lazyrl.util.cache import enable_compilation_cache


@dataclasses.dataclass(frozen=True)
class Launch:
  """The runs of one command: a config and a run directory each, and the seeds they share.

  ``out`` is the run directory of a single run, or the parent folder of interleaved runs.
  ``sized``: ``expert_size`` is to grow to a larger dataset (:func:`sized_to`, which
  :func:`load_dataset` and :func:`train` apply; new runs whose overrides do not set it).
  ``shared_exploration``: every seed uses the one default dataset (rolled out with seed
  :data:`lazyrl.datasets.experts.DEFAULT_DATASET_SEED`) instead of its own.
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
  """Fresh runs of ``algos`` on ``env`` (``make_config(env, algo, **overrides)`` each), with
  ``expert_size`` grown to a larger dataset unless the overrides set it (:func:`config_runs`)."""
  algos, overrides = list(algos), dict(overrides or {})
  if len(set(algos)) != len(algos):
    raise LazyRLError(f"--algo lists an algorithm twice: {' '.join(algos)}")
  configs = tuple(make_config(env, algo, **overrides) for algo in algos)
  return config_runs(configs, seeds, out, shared_exploration, sized="expert_size" not in overrides)


def config_runs(configs: Sequence[Config], seeds: Sequence[int] = range(5), out: str | None = None,
                shared_exploration: bool = False, sized: bool = False) -> Launch:
  """Fresh runs of ``configs`` (one env, distinct algorithms) over ``seeds``.

  ``out`` defaults to :func:`lazyrl.run.rundir.default_out_dir`; with several configs each trains
  into ``out/ENV-ALGO``. ``shared_exploration``: one default dataset for every seed
  (:func:`load_dataset`). ``sized``: :func:`train` grows ``expert_size`` to a larger dataset
  (:func:`expert_size_from_dataset`), as :func:`new_runs` does; else ν is the dataset's first
  ``config.nu_size`` rows.
  """
  configs, seeds = tuple(configs), tuple(int(s) for s in seeds)
  if not configs or not seeds:
    raise LazyRLError(f"a run needs at least one algorithm and one seed, got {len(configs)} configs and "
                      f"seeds {list(seeds)}")
  if len(set(seeds)) != len(seeds):
    raise LazyRLError(f"the seeds list a seed twice: {list(seeds)}")
  if len({c.env for c in configs}) > 1 or len({c.algo for c in configs}) < len(configs):
    raise LazyRLError(f"the runs of one launch share the env and differ in algorithm, got "
                      f"{', '.join(f'{c.algo} on {c.env}' for c in configs)}")
  given = out
  out = out or rundir.default_out_dir(*configs)
  env = configs[0].env
  dirs = (out,) if len(configs) == 1 else tuple(os.path.join(out, f"{env}-{c.algo}") for c in configs)
  if given and os.path.exists(given) and not os.path.isdir(given):
    raise LazyRLError(f"--out {given!r} exists and is not a directory")
  return Launch(configs, seeds, out, dirs, resume=False, sized=sized, shared_exploration=bool(shared_exploration))


def resume_runs(path: str, env: str | None = None) -> Launch:
  """The runs in ``path`` (a run directory, or a folder of runs) to continue from their checkpoints.

  They must share the env and the seeds (and match ``env`` when given). The launch's
  :attr:`Launch.epochs` is the run length they were started with (the longest, if they differ).
  """
  dirs = rundir.run_dirs(path)
  records = [rundir.read_run(d) for d in dirs]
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
  using ν gets :func:`expert_size_from_dataset` (:func:`sized_to`); the launch returned holds the
  sized configs.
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
  return sized_to(launch, exploration), exploration


def sized_to(launch: Launch, exploration: Exploration | None) -> Launch:
  """For a launch with ``sized``: its configs that use ν with :func:`expert_size_from_dataset`
  (the launch returned has ``sized`` off); any other launch as it is."""
  if not launch.sized or exploration is None:
    return launch
  configs = tuple(expert_size_from_dataset(c, exploration) if c.uses_exploration else c for c in launch.configs)
  return dataclasses.replace(launch, configs=configs, sized=False)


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


def enable_cache(options: RunOptions) -> str | None:
  """JAX's persistent compilation cache of ``options.compile_cache``
  (:func:`lazyrl.util.cache.enable_compilation_cache`), and beside its programs the traced init and
  epoch (:mod:`lazyrl.run.program_cache`, in its ``lazyrl-programs`` folder); its directory, or None
  when off."""
  path = options.compile_cache
  if path not in (None, "off") and os.path.exists(path) and not os.path.isdir(path):
    raise LazyRLError(f"--compile-cache {path!r} exists and is not a directory")
  chosen = enable_compilation_cache(path)
  program_cache.set_directory(None if chosen is None else os.path.join(chosen, program_cache.FOLDER))
  return chosen


def make_runs(launch: Launch, exploration: Exploration | None, epochs: int | None = None,
              options: RunOptions = RunOptions()) -> list[runner.Run]:
  """A :class:`lazyrl.run.runner.Run` per config, ready to step (:meth:`~lazyrl.run.runner.Run.new`,
  or :meth:`~lazyrl.run.runner.Run.resume` for runs to resume), each holding its folder.

  ``epochs`` is the run length recorded in each run's ``config.json`` (default: for new runs
  :attr:`Launch.epochs`, for resumed ones the length each recorded). Should one fail, those made
  before it are closed.
  """
  target = epochs if epochs is not None or launch.resume else launch.epochs
  make = runner.Run.resume if launch.resume else runner.Run.new
  runs = []
  try:
    for c, d in zip(launch.configs, launch.dirs):
      runs.append(make(c, launch.seeds, exploration if c.uses_exploration else None, d, target, options))
  except BaseException:
    for run in runs:
      run.close()
    raise
  return runs


def train(launch: Launch, exploration: Exploration | None, epochs: int | None = None,
          options: RunOptions = RunOptions()) -> bool:
  """Trains the launch's runs to ``epochs`` (default :attr:`Launch.epochs`: for resumed runs the
  length they were started with; another ``epochs`` becomes their recorded length, with a line on
  stderr), interleaved when several, as ``options`` says (:class:`lazyrl.run.options.RunOptions`:
  ``train.py``'s run flags).

  The one way runs are trained: a launch with ``sized`` first grows ``expert_size`` to
  ``exploration`` (:func:`sized_to`), ``options.compile_cache`` is turned on
  (:func:`enable_cache`), and the epochs are compiled first (a line on stderr before and after).
  True when every run reached ``epochs`` (see :func:`lazyrl.run.runner.train_interleaved` for the
  budget and for the exception a frozen seed raises at the end).
  """
  enable_cache(options)
  launch = sized_to(launch, exploration)
  if launch.resume and epochs is not None and epochs != launch.epochs:
    print(f"lazyrl: --epochs {epochs} changes the run length of {launch.out} from the {launch.epochs} "
          f"epochs it was started with (recorded in its config.json)", file=sys.stderr, flush=True)
  target = launch.epochs if epochs is None else epochs
  runs = make_runs(launch, exploration, target, options)
  return runner.train_interleaved(runs, target, options, precompile=True)
