"""The speed levers kept as patches (benchmarks/levers/): each applies to today's src/, and the
Pallas layers compute what XLA's layers compute (kernels run in interpret mode on the CPU)."""
import glob
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PATCHES = sorted(glob.glob(os.path.join(ROOT, "benchmarks", "levers", "*.patch")))


def patched_tree(tmp_path, names) -> str:
  shutil.copytree(os.path.join(ROOT, "src"), tmp_path / "src")
  for name in names:
    with open(os.path.join(ROOT, "benchmarks", "levers", f"{name}.patch")) as f:
      r = subprocess.run(["patch", "-s", "-p1", "-d", str(tmp_path)], stdin=f, capture_output=True, text=True)
    assert r.returncode == 0, (name, r.stdout, r.stderr)
  return str(tmp_path / "src")


@pytest.mark.parametrize("path", PATCHES, ids=os.path.basename)
def test_each_lever_applies_to_the_library(path, tmp_path):
  patched_tree(tmp_path, [os.path.basename(path)[:-len(".patch")]])


CHECK = r'''
import functools, sys
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_default_matmul_precision", "highest")
from lazyrl.engine import ensemble, networks, pallas_ensemble as pe
assert "pallas_ensemble" in open(networks.__file__).read() and "pallas_ensemble" in open(ensemble.__file__).read()

def close(a, b, rtol=1e-5):
  for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
    scale = float(jnp.max(jnp.abs(y))) + 1e-6
    assert float(jnp.max(jnp.abs(x - y))) <= rtol * scale, (x.shape, float(jnp.max(jnp.abs(x - y))), scale)

# XLA's layers first (the CPU backend), then the Pallas path the GPU takes, its kernels interpreted
params = ensemble.init_params(jax.random.key(0), 3, 5, 4, 72, 2)
params = jax.tree.map(lambda p: p + 0.1 * jax.random.normal(jax.random.key(4), p.shape), params)
x = jax.random.normal(jax.random.key(1), (3, 50, 5)); y = jax.random.normal(jax.random.key(2), (3, 50, 4))
mask = jnp.arange(50) < 41
nll = lambda p: ensemble.nll_loss(p, x, y, mask, -10.0, 0.5)
want = jax.value_and_grad(nll)(params)
net = networks.Networks(3, 2, 40, False)
_, cp = net.init(jax.random.key(0))
cp = jax.tree.map(lambda p: p + 0.1 * jax.random.normal(jax.random.key(3), p.shape), cp)
obs = jax.random.normal(jax.random.key(5), (2, 9, 3)); act = jax.random.normal(jax.random.key(6), (2, 9, 2))
q = lambda c, a: jnp.sum(jnp.sin(net.min_q(c, obs, a)))
q_want = net.q_values(cp, obs, act), jax.grad(q, argnums=(0, 1))(cp, act)

pe.mlp = functools.partial(pe.mlp, tiles=pe.Tiles(32, 16, 4, 2), interpret=True)
jax.default_backend = lambda: "gpu"
close(jax.value_and_grad(nll)(params), want)
close((net.q_values(cp, obs, act), jax.grad(q, argnums=(0, 1))(cp, act)), q_want)
print("ok")
'''


def test_the_pallas_layers_compute_xlas_layers_and_their_gradients(tmp_path):
  """The ensemble's NLL and its gradient, the twin critics' Q and the gradients of min Q (the
  actor's loss needs the action's), through the Pallas path of the patched tree against XLA's, on
  shapes that are no powers of two (masked tiles)."""
  src = patched_tree(tmp_path, ["pallas_layers", "pallas_ensemble", "pallas_critic"])
  env = dict(os.environ, PYTHONPATH=src + os.pathsep + os.environ.get("PYTHONPATH", ""))
  r = subprocess.run([sys.executable, "-c", CHECK], env=env, capture_output=True, text=True, timeout=600)
  assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr[-3000:]
