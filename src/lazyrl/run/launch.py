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
from lazyrl.datasets.by_name import load_exploration
from lazyrl.datasets.format import Exploration
from lazyrl.errors import LazyRLError
from lazyrl.run import runner


@dataclasses.dataclass(frozen=True)
class Launch:
  """The runs of one command: a config and a run directory each, and the seeds they share.

  ``out`` is the run directory of a single run, or the parent folder of interleaved runs.
  ``sized`` tells :func:`load_dataset` to size ``expert_size`` to the dataset (new runs whose
  overrides do not set it).
  """

  configs: tuple[Config, ...]
  seeds: tuple[int, ...]
  out: str
  dirs: tuple[str, ...]
  resume: bool = False
  sized: bool = False

  @property
  def env(self) -> str:
    return self.configs[0].env

  @property
  def epochs(self) -> int:
    """The default run length: the longest of the configs' paper run lengths."""
    return max(c.num_epochs for c in self.configs)

  @property
  def uses_exploration(self) -> bool:
    return any(c.uses_exploration for c in self.configs)


def new_runs(env: str, algos: Sequence[str] = ("lamps",), seeds: Sequence[int] = range(5),
             overrides: Mapping[str, Any] | None = None, out: str | None = None) -> Launch:
  """Fresh runs of ``algos`` on ``env`` (``make_config(env, algo, **overrides)`` each).

  ``out`` defaults to :func:`lazyrl.run.runner.default_out_dir`; with several algorithms each
  trains into ``out/ENV-ALGO``.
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
  return Launch(configs, seeds, out, dirs, resume=False, sized="expert_size" not in overrides)


def resume_runs(path: str, env: str | None = None) -> Launch:
  """The runs in ``path`` (a run directory, or a folder of runs) to continue from their checkpoints.

  They must share the env and the seeds (and match ``env`` when given).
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
  return Launch(configs, tuple(int(s) for s in seeds), out, tuple(dirs), resume=True, sized=False)


def expert_size_from_dataset(config: Config, exploration: Exploration) -> Config:
  """``config`` with ``expert_size`` grown to use a larger dataset whole.

  ν is the exploration data (docs/algorithm.md §1.5 step 4): a dataset larger than the preset's ν sets
  ``expert_size`` to its rows beyond the initial ones (e.g. ``pointmaze:50000``, the 50000-sample
  maze run of paper Fig. 4). A dataset no larger returns ``config`` itself (and ``lazyrl.init``
  says when it is too small).
  """
  extra = config.nu_size - config.expert_size  # the initial rows, where ν includes them
  n = int(exploration.observations.shape[0]) - extra
  if n <= config.expert_size:
    return config
  print(f"lazyrl: expert_size={n} from the exploration dataset ({n + extra} transitions; preset "
        f"{config.expert_size}); set expert_size=N (train.py: --set expert_size=N) to use only its "
        f"first rows", file=sys.stderr)
  return validate(dataclasses.replace(config, expert_size=n))


def load_dataset(launch: Launch, source: str | os.PathLike | None = None) -> tuple[Launch, Exploration | None]:
  """Loads the exploration dataset of the runs that use one (``None`` if none does).

  ``source`` is a file or ``ENV[:SAMPLES]`` (:func:`lazyrl.datasets.by_name.load_exploration`;
  default: the env's shipped dataset). For a launch with ``sized``, every config using ν gets
  :func:`expert_size_from_dataset`; the launch returned holds the sized configs.
  """
  if not launch.uses_exploration:
    return launch, None
  exploration = load_exploration(source or launch.env, env=launch.env)
  if launch.sized:
    configs = tuple(expert_size_from_dataset(c, exploration) if c.uses_exploration else c
                    for c in launch.configs)
    launch = dataclasses.replace(launch, configs=configs)
  return launch, exploration


def make_runs(launch: Launch, exploration: Exploration | None, overwrite: bool = False,
              devices: int | None = None) -> list[runner.Run]:
  """A :class:`lazyrl.run.runner.Run` per config, ready to step (fresh, or restored if resuming)."""
  return [runner.Run(c, launch.seeds, exploration if c.uses_exploration else None, d,
                     resume=launch.resume, overwrite=overwrite, devices=devices)
          for c, d in zip(launch.configs, launch.dirs)]


def train(launch: Launch, exploration: Exploration | None, epochs: int | None = None,
          overwrite: bool = False, devices: int | None = None, progress: bool = True,
          checkpoint_every: int = 1, budget_s: float | None = None) -> bool:
  """Trains the launch's runs to ``epochs`` (default :attr:`Launch.epochs`), interleaved when
  several (compiled first, one after another); True when every run reached it (see
  :func:`lazyrl.run.runner.train_interleaved` for ``budget_s``)."""
  runs = make_runs(launch, exploration, overwrite=overwrite, devices=devices)
  return runner.train_interleaved(runs, launch.epochs if epochs is None else epochs, progress=progress,
                                  checkpoint_every=checkpoint_every, budget_s=budget_s,
                                  precompile=len(runs) > 1)
