"""The engine's numbers, saved or compared bitwise: a check that a refactoring changes no number.

    python tools/engine_numbers.py save DIR        # at the base commit
    python tools/engine_numbers.py compare DIR     # after the change: "TOTAL n leaves compared, 0 differ"
    python tools/engine_numbers.py compare DIR pointmaze-lamps   # some configs only

For the tests' tiny config (tests/engine_helpers.py) of the 5 algorithms x {halfcheetah,
pointmaze}, 2 seeds: every leaf of the state after init and after 2 epochs of the vmapped epoch
(mbrl.lamps_step_seeds, as runner.epoch_seeds runs it) and both epochs' metrics, on the CPU with
the test suite's XLA flags. Run from the repository root; one file per config in DIR."""
import os, sys
if len(sys.argv) < 3 or sys.argv[1] not in ("save", "compare"):
  print("engine_numbers.py: error: usage: engine_numbers.py save|compare DIR [ENV-ALGO...]", file=sys.stderr)
  sys.exit(2)
sys.path.insert(0, os.path.join(os.getcwd(), "tests"))
from xla_flags import suite_flags
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("XLA_FLAGS", suite_flags())
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_compilation_cache_dir", os.path.expanduser("~/.cache/lazyrl/jax-test-cache"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)
from lazyrl.engine import mbrl
from engine_helpers import tiny_config, exploration

ALGOS = ("lamps", "lamps-mm", "mbpo", "mbpo-sysid", "mbpo-sysid-2x")
ENVS = ("pointmaze", "halfcheetah")
init_seeds = jax.jit(jax.vmap(mbrl.init, in_axes=(None, 0, None)), static_argnums=0)
epoch_seeds = jax.jit(mbrl.lamps_step_seeds, static_argnums=0)

def leaves(tree, prefix):
  out = {}
  for path, x in jax.tree_util.tree_flatten_with_path(tree)[0]:
    if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
      x = jax.random.key_data(x)
    out[prefix + jax.tree_util.keystr(path)] = np.asarray(x)
  return out

mode, d = sys.argv[1], sys.argv[2]
only = sys.argv[3:]
os.makedirs(d, exist_ok=True)
total = differ = 0
for env in ENVS:
  for algo in ALGOS:
    name = f"{env}-{algo}"
    if only and name not in only:
      continue
    cfg = tiny_config(env, algo)
    ex = None if algo == "mbpo" else exploration(env)
    keys = jax.vmap(jax.random.key)(jnp.asarray([0, 1], jnp.uint32))
    states = init_seeds(cfg, keys, ex)
    arrays = leaves(states, "init")
    for e in range(2):
      states, m = epoch_seeds(cfg, states)
      arrays |= leaves(m, f"metrics{e}")
    arrays |= leaves(states, "state")
    path = os.path.join(d, name + ".npz")
    if mode == "save":
      np.savez(path, **{f"{i:04d}": v for i, v in enumerate(arrays.values())},
               names=np.array(list(arrays)))
      print(name, len(arrays), "leaves saved", flush=True)
    else:
      ref = np.load(path)
      names = list(ref["names"])
      vals = list(arrays.values())
      assert len(names) == len(vals), (name, len(names), len(vals))
      bad = [names[i] for i, v in enumerate(vals) if not np.array_equal(ref[f"{i:04d}"], v, equal_nan=True)
             or ref[f"{i:04d}"].dtype != v.dtype]
      total += len(vals); differ += len(bad)
      renamed = [(a, b) for a, b in zip(names, arrays) if a != b]
      print(name, len(vals), "leaves compared,", len(bad), "differ", bad[:10],
            f"({len(renamed)} renamed paths)" if renamed else "", flush=True)
if mode == "compare":
  print("TOTAL", total, "leaves compared,", differ, "differ")
