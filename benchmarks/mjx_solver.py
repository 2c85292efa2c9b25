"""What the MJX constraint-solver setting (``Config.mjx_solver``) costs and changes, per env.

For each env and each setting of ``lazyrl.envs.registry.MJX_SOLVERS`` ("brax": the env's own MJX
options; "fast": Newton, 1 iteration, 4 line-search steps, as Brax sets for ant and humanoid), it
times a jitted ``lax.scan`` of ``--steps`` real env steps at each ``--batch`` (uniform random
actions; compile timed apart; median of ``--repeats``) and compares the two settings' trajectories
from the same initial states under the same actions: the mean absolute reward difference per step
and the RMS observation difference after 10 and after ``--steps`` steps, next to the RMS of the
observation itself. One JSON file per run in ``--out`` (default ``benchmarks/results/``).

    python benchmarks/mjx_solver.py --envs halfcheetah hopper walker2d ant --batch 5 2048
"""
from __future__ import annotations

import argparse
import datetime
import os
import statistics
import sys
import time

import jax
import jax.numpy as jnp

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "src"))

from lazyrl.envs import registry  # noqa: E402
from common import commit as commit_id, device_name, write_rows_result  # noqa: E402  (same labels as every benchmark)


def rollout_fn(env, steps: int):
  """jit((states, key) -> (rewards [steps, B], observations [steps, B, obs])) with random actions."""

  def roll(states, key):
    def one(st, k):
      a = jax.random.uniform(k, (st.obs.shape[0], env.action_size), minval=-1.0, maxval=1.0)
      st = jax.vmap(env.step)(st, a)
      return st, (st.reward, st.obs)

    return jax.lax.scan(one, states, jax.random.split(key, steps))[1]

  return jax.jit(roll)


def time_rollout(env, batch: int, steps: int, repeats: int):
  """``(compile_s, median run_s, (rewards, observations))`` of :func:`rollout_fn` from ``batch``
  reset states: the first call (compile and run) timed apart, then ``repeats`` timed calls."""
  states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
  roll = rollout_fn(env, steps)
  t = time.perf_counter()
  out = jax.block_until_ready(roll(states, jax.random.PRNGKey(1)))
  compile_s = time.perf_counter() - t
  times = []
  for _ in range(repeats):
    t = time.perf_counter()
    jax.block_until_ready(roll(states, jax.random.PRNGKey(1)))
    times.append(time.perf_counter() - t)
  return compile_s, statistics.median(times), out


def measure(name: str, solver: str, batch: int, steps: int, repeats: int):
  compile_s, run_s, out = time_rollout(registry.make_env(name, "mjx", solver), batch, steps, repeats)
  return dict(env=name, mjx_solver=solver, batch=batch, steps=steps, compile_s=round(compile_s, 3),
              run_s=round(run_s, 5), env_steps_per_s=round(batch * steps / run_s, 1)), out


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  p.add_argument("--envs", nargs="+", default=["halfcheetah", "hopper", "walker2d", "ant"],
                 choices=registry.env_names())
  p.add_argument("--batch", type=int, nargs="+", default=[5])
  p.add_argument("--steps", type=int, default=200, help="env steps per timed scan (default 200)")
  p.add_argument("--repeats", type=int, default=3)
  p.add_argument("--out", default=os.path.join(HERE, "results"))
  p.add_argument("--tag", default="")
  args = p.parse_args(argv)
  if min(args.batch) < 1 or args.steps < 10 or args.repeats < 1:
    p.error("--batch must be >= 1, --steps >= 10 and --repeats >= 1")
  rows = []
  for name in args.envs:
    for batch in args.batch:
      res = {}
      for solver in registry.MJX_SOLVERS:
        row, (rew, obs) = measure(name, solver, batch, args.steps, args.repeats)
        res[solver] = (rew, obs)
        rows.append(row)
        print(f"[mjx_solver] {name:12s} {solver:5s} batch {batch:5d}: {row['env_steps_per_s']:12.1f} steps/s "
              f"(compile {row['compile_s']:.1f} s)", file=sys.stderr, flush=True)
      (rb, ob), (rf, of) = res["brax"], res["fast"]
      rms = lambda x: float(jnp.sqrt(jnp.mean(jnp.square(x))))  # noqa: E731
      rows[-1].update(
          speedup_vs_brax=round(rows[-2]["run_s"] / rows[-1]["run_s"], 3),
          mean_abs_reward_diff=float(jnp.mean(jnp.abs(rb - rf))), mean_reward_brax=float(rb.mean()),
          mean_reward_fast=float(rf.mean()), obs_rms=rms(ob), obs_rms_diff_step10=rms(ob[9] - of[9]),
          obs_rms_diff_last=rms(ob[-1] - of[-1]))
      print(f"[mjx_solver] {name:12s} fast/brax speed-up {rows[-1]['speedup_vs_brax']:.2f}x, "
            f"reward diff {rows[-1]['mean_abs_reward_diff']:.4f}/step, obs RMS diff at step 10 "
            f"{rows[-1]['obs_rms_diff_step10']:.4f} (obs RMS {rows[-1]['obs_rms']:.3f})", file=sys.stderr, flush=True)
  result = dict(benchmark="mjx_solver", device=device_name(), jax_version=jax.__version__,
                commit=commit_id(), date=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                fast_options={k: int(v) for k, v in registry.FAST_MJX_OPTIONS.items()}, rows=rows,
                command=" ".join(["python", "benchmarks/mjx_solver.py"] + (argv if argv is not None else sys.argv[1:])))
  write_rows_result(args.out, "mjx_solver", args.tag, result)
  return 0


if __name__ == "__main__":
  sys.exit(main())
