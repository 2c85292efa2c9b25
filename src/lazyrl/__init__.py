"""lazyrl: lazy model-based RL (LAMPS, LAMPS-MM and their baselines) in JAX on Brax/MJX.

Public API::

    config = lazyrl.make_config("ant", algo="lamps")           # paper hyperparameters (docs/algorithm.md §1.2)
    exploration = lazyrl.load_exploration("ant")                 # shipped default, or a path
    state = lazyrl.init(config, jax.random.key(0), exploration)  # one seed's training state
    state, metrics = jax.jit(lazyrl.lamps_step, static_argnums=0)(config, state)   # one epoch
"""
from lazyrl.util import quiet as _quiet

# the known third-party start-up noise is filtered (lazyrl.util.quiet); LAZYRL_QUIET_IMPORTS=0 keeps it
with _quiet.third_party_imports():
  from lazyrl.engine.mbrl import TrainingState, evaluate, init, lamps_step
  from lazyrl.config import ALGOS, Config, make_config
  from lazyrl.datasets.by_name import load_exploration
  from lazyrl.datasets.format import Exploration, save_exploration
  from lazyrl.envs.registry import env_names, make_env
  from lazyrl.errors import CheckpointError, ExplorationError, LazyRLError

from lazyrl.version import __version__

__all__ = [
    "ALGOS", "CheckpointError", "Config", "Exploration", "ExplorationError", "LazyRLError",
    "TrainingState", "env_names", "evaluate", "init", "lamps_step", "load_exploration",
    "make_config", "make_env", "save_exploration", "__version__",
]
