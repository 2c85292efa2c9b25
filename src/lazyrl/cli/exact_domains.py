"""Reproduce Figure 2 (a)–(e) of Vemula et al. (ICML 2023): the exact domains, all seeds vmapped.

    python scripts/exact_domains.py {helicopter,widetree,lds} --seeds 10 --out DIR [--iterations K]

Writes DIR/<domain>.json (per algorithm and metric, one list per seed, one value per iteration,
index 0 = before the first fit; plus the expert's values), DIR/<domain>_*.png panels and
DIR/<domain>_table.md (final numbers, mean ± standard error).
Runs in float64 (this process enables jax_enable_x64).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time

DOMAINS = ("helicopter", "widetree", "lds")
HELICOPTER_ONLY = ("correct_rotation", "standard_controller", "linearization")


def parse_args(argv=None):
  from lazyrl.run.cli import ArgumentParser, int_at_least  # pylint: disable=import-outside-toplevel
  p = ArgumentParser(prog="exact_domains.py", description=__doc__.split("\n\n")[0])
  p.add_argument("domain", choices=DOMAINS, help="which exact domain")
  p.add_argument("--seeds", type=int_at_least("--seeds", 1), default=10, help="number of seeds (default 10)")
  p.add_argument("--first-seed", type=int_at_least("--first-seed", 0), default=0, help="seeds are first..first+n-1")
  p.add_argument("--iterations", type=int_at_least("--iterations", 1), default=None,
                 help="iterations (default: the paper's, helicopter 20, widetree 100, lds 50)")
  p.add_argument("--out", required=True, help="output directory (created if missing)")
  p.add_argument("--correct-rotation", action="store_true",
                 help="helicopter: physically correct orientation update (default: the original's)")
  p.add_argument("--standard-controller", action="store_true",
                 help="helicopter: textbook iLQR controller ū+αk+K(x−x̄) (default: the original's form)")
  p.add_argument("--linearization", choices=("fd", "jacfwd"), default=None,
                 help="helicopter: finite differences (default, the original) or jax.jacfwd")
  p.add_argument("--optimizer", choices=("lbfgs", "bfgs"), default=None,
                 help="helicopter/lds model fits: optax L-BFGS (default) or jax.scipy BFGS")
  p.add_argument("--no-plots", action="store_true", help="write the JSON only")
  p.add_argument("--quiet", action="store_true", help="no progress bars")
  args = p.parse_args(argv)
  if args.domain != "helicopter":
    used = [f"--{n.replace('_', '-')}" for n in HELICOPTER_ONLY if getattr(args, n) not in (None, False)]
    if used:
      p.error(f"{', '.join(used)} only applies to the helicopter domain (got domain {args.domain!r})")
  if args.domain == "widetree" and args.optimizer is not None:
    p.error("--optimizer applies to the helicopter and lds domains only (widetree has no continuous fit)")
  if os.path.exists(args.out) and not os.path.isdir(args.out):
    p.error(f"--out {args.out!r} exists and is not a directory")
  return args


def _commit():
  try:
    out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                         cwd=os.path.dirname(os.path.abspath(__file__)), check=True)
    return out.stdout.strip()
  except (OSError, subprocess.CalledProcessError):
    return None


def main(argv=None):
  args = parse_args(argv)
  try:
    os.makedirs(args.out, exist_ok=True)
  except OSError as e:
    sys.stderr.write(f"exact_domains.py: error: cannot create --out {args.out!r}: {e.strerror}\n")
    return 2
  if not os.access(args.out, os.W_OK):
    sys.stderr.write(f"exact_domains.py: error: --out {args.out!r} is not writable\n")
    return 2

  import jax

  jax.config.update("jax_enable_x64", True)
  from tqdm import tqdm

  from lazyrl.exact import experiments, plots, report

  def progress(label, total):
    return None if args.quiet else tqdm(total=total, desc=label, unit="it", leave=True)

  options = {k: v for k, v in {
      "correct_rotation": args.correct_rotation, "standard_controller": args.standard_controller,
      "linearization": args.linearization, "optimizer": args.optimizer}.items() if v not in (None, False)}
  seeds = list(range(args.first_seed, args.first_seed + args.seeds))
  start = time.time()
  result = experiments.run_domain(args.domain, seeds, args.iterations, options, progress)
  wall = time.time() - start
  result["run"] = {"command": " ".join(["python", "scripts/exact_domains.py"] + (argv or sys.argv[1:])),
                   "commit": _commit(), "wall_time_s": round(wall, 1), "machine": platform.processor() or platform.machine(),
                   "cpu_count": os.cpu_count(), "jax": jax.__version__, "backend": jax.default_backend(),
                   "x64": True, "options": options}
  path = os.path.join(args.out, f"{args.domain}.json")
  with open(path, "w") as f:
    json.dump(result, f)
  table = os.path.join(args.out, f"{args.domain}_table.md")
  with open(table, "w") as f:
    f.write(report.summary_table(result) + "\n")
  written = [path, table]
  if not args.no_plots:
    written += plots.PANELS[args.domain](result, args.out)
  print(f"{args.domain}: {len(seeds)} seeds in {wall:.1f} s -> " + ", ".join(written))
  return 0


if __name__ == "__main__":
  sys.exit(main())
