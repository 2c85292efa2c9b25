"""Trace and compile seconds of the tests' tiny-config ``init`` and ``lamps_step`` under several
XLA:CPU flag sets, each in a fresh process (so nothing is cached between them).

    python benchmarks/compile_flags.py                    # every variant, pointmaze and halfcheetah
    python benchmarks/compile_flags.py --child ENV...     # one process under $XLA_FLAGS: one JSON line

Writes ``--out``/``compile_flags_cpu.jsonl``, one line per variant. The base flags are the test
suite's ``FAST_COMPILE`` (``tests/xla_flags.py``); each variant adds one switch to them.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.join(HERE, "..", "tests"), os.path.join(HERE, "..", "src")]
from xla_flags import FAST_COMPILE, OLDER_EMITTERS  # noqa: E402  (imports no JAX)

VARIANTS = ("", "--xla_cpu_copy_insertion_use_region_analysis=false", "--xla_cpu_use_thunk_runtime=false",
            "--xla_cpu_parallel_codegen_split_count=1", OLDER_EMITTERS)


def timed(fn):
  """``fn()`` and the seconds it took."""
  t = time.perf_counter()
  out = fn()
  return out, round(time.perf_counter() - t, 2)


def child(envs: list[str]) -> dict:
  def imports():
    import jax  # pylint: disable=import-outside-toplevel
    import lazyrl  # pylint: disable=import-outside-toplevel
    import engine_helpers  # pylint: disable=import-outside-toplevel
    return jax, lazyrl, engine_helpers
  (jax, lazyrl, helpers), import_s = timed(imports)
  out = {"flags": os.environ.get("XLA_FLAGS", ""), "import_s": import_s}
  for env in envs:
    cfg, ex = helpers.tiny_config(env, "lamps"), helpers.exploration(env)
    low, trace_init = timed(lambda: jax.jit(lambda k: lazyrl.init(cfg, k, ex)).lower(jax.random.key(0)))
    init, compile_init = timed(low.compile)
    state = init(jax.random.key(0))
    low, trace_step = timed(lambda: jax.jit(lambda s: lazyrl.lamps_step(cfg, s)).lower(state))
    step, compile_step = timed(low.compile)
    _, run_step = timed(lambda: jax.block_until_ready(step(state)))
    out[env] = dict(trace_init=trace_init, compile_init=compile_init, trace_step=trace_step,
                    compile_step=compile_step, run_step=run_step)
  return out


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--child", nargs="+", metavar="ENV", help=argparse.SUPPRESS)
  p.add_argument("--envs", nargs="+", default=["pointmaze", "halfcheetah"])
  p.add_argument("--out", default=os.path.join(HERE, "results"))
  args = p.parse_args(argv)
  if args.child:
    print(json.dumps(child(args.child)))
    return 0
  import common  # pylint: disable=import-outside-toplevel
  lines = []
  for v in VARIANTS:
    env = dict(os.environ, XLA_FLAGS=f"{FAST_COMPILE} {v}".strip(), JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, __file__, "--child", *args.envs], env=env, capture_output=True, text=True)
    row = json.loads(r.stdout.strip().splitlines()[-1]) if r.returncode == 0 else {"flags": env["XLA_FLAGS"], "error": r.stderr[-300:]}
    row.update(commit=common.commit(), device=common.device_name())
    lines.append(json.dumps(row)); print(lines[-1], flush=True)
  os.makedirs(args.out, exist_ok=True)
  path = os.path.join(args.out, "compile_flags_cpu.jsonl")
  with open(path + ".tmp", "w") as f:
    f.write("\n".join(lines) + "\n")
  os.replace(path + ".tmp", path)
  return 0


if __name__ == "__main__":
  sys.exit(main())
