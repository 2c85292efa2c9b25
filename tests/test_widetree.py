"""WideTree (docs/algorithm.md Part 4): MDP, model class, losses against exact expectations, Hedge loop."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lazyrl.exact import buffer as buf_lib
from lazyrl.exact import widetree as W
from lazyrl.exact.envs import widetree as wt


@pytest.fixture(autouse=True)
def x64():
  with jax.enable_x64(True):
    yield


_step_many = jax.jit(jax.vmap(wt.step, in_axes=(None, None, None, 0)))


def _samples(tree, s, a, n=4000, seed=0):
  keys = jax.random.split(jax.random.PRNGKey(seed), n)
  return np.asarray(_step_many(tree, jnp.int32(s), jnp.int32(a), keys))


def test_real_world_transitions():
  real = wt.real_world()
  n = 4000
  for a, intended in ((0, 2), (1, 3)):
    nxt = _samples(real, 1, a, n)
    assert set(nxt) == {2, 3}
    assert abs(np.mean(nxt == intended) - 0.7) < 4 * np.sqrt(0.21 / n)
  assert set(_samples(real, 2, 0)) == {4} and set(_samples(real, 3, 1)) == {5}
  for s, a, lo in ((4, 0, 6), (4, 1, 31), (5, 0, 56), (5, 1, 81)):
    leaves = _samples(real, s, a)
    assert leaves.min() >= lo and leaves.max() <= lo + 24 and len(set(leaves)) == 25
  assert set(_samples(real, 77, 1)) == {77}  # leaves are terminal


def test_model_class():
  models = wt.model_class(jax.random.PRNGKey(0), 3)
  assert models.left.tolist() == [3, 2, 2] and models.right.tolist() == [2, 3, 3]
  assert models.first_parent.tolist() == [4, 5, 5] and models.second_parent.tolist() == [5, 4, 4]
  np.testing.assert_array_equal(models.buckets[0].ravel(), np.arange(6, 106))
  for j in (1, 2):
    assert sorted(np.asarray(models.buckets[j]).ravel().tolist()) == list(range(6, 106))
  assert not np.array_equal(models.buckets[1], models.buckets[2])
  pol = jax.vmap(wt.optimal_policy)(models, jax.random.split(jax.random.PRNGKey(1), 3))
  assert pol[:, 1].tolist() == [0, 1, 1]
  v = np.asarray(wt.values())
  assert v[1] == 0.3 and v[2] == 1.0 and v.sum() == 1.3


def test_episode_and_costs():
  real = wt.real_world()
  pol = wt.optimal_policy(real, jax.random.PRNGKey(0))
  eps = jax.jit(jax.vmap(lambda k: wt.episode(real, pol, k)))(jax.random.split(jax.random.PRNGKey(1), 20_000))
  s, a, c, s_next = (np.asarray(e) for e in eps)
  assert np.all(s[:, 0] == 1) and np.all(s_next[:, 2] >= 6)
  np.testing.assert_array_equal(s[:, 1:], s_next[:, :-1])
  np.testing.assert_allclose(c.sum(1).mean(), 0.3, atol=4 * np.sqrt(0.21 / 20_000))
  assert float(W.expected_real_cost(pol)) == pytest.approx(0.3)


def test_loss_expectations():
  """Root transitions: value mismatch 0.42 (good) / 0.58 (bad); classification: bad is right below."""
  real, models = wt.real_world(), wt.model_class(jax.random.PRNGKey(0), 2)
  pol = wt.optimal_policy(real, jax.random.PRNGKey(1))
  eps = jax.vmap(lambda k: wt.episode(real, pol, k))(jax.random.split(jax.random.PRNGKey(2), 3000))
  s, a, c, s_next = (e.reshape(-1) for e in eps)
  data = buf_lib.Buffer({"s": s, "a": a, "c": c, "s_next": s_next}, jnp.asarray(s.shape[0]))
  losses = {}
  for algo in W.ALGOS:
    cfg = W.WideTreeConfig(algo=algo)
    f = jax.jit(lambda k: W.model_losses(cfg, models, data, k))
    losses[algo] = np.mean([np.asarray(f(k)) for k in jax.random.split(jax.random.PRNGKey(3), 5)], 0)
  # value moment: only root transitions (1/3 of the data) can mismatch
  np.testing.assert_allclose(losses["lamps-mm"], [0.58 / 3, 0.42 / 3], atol=0.006)
  # classification: bad errs at the root (0.58) and on the parent's leaf (24/25); good errs at the
  # root (0.42), always at states 2/3 (swapped parents) and almost always on the leaf
  np.testing.assert_allclose(losses["sysid"], [(0.58 + 0 + 24 / 25) / 3, (0.42 + 1 + 1 - 1 / 100) / 3],
                             atol=0.01)


def _script():
  import importlib.util
  import pathlib

  path = pathlib.Path(__file__).resolve().parents[1] / "scripts" / "exact_domains.py"
  spec = importlib.util.spec_from_file_location("exact_domains_script", path)
  mod = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(mod)
  return mod


@pytest.mark.parametrize("argv", [
    ["pendulum", "--out", "x"], ["lds", "--seeds", "0", "--out", "x"], ["lds", "--seeds", "two", "--out", "x"],
    ["lds", "--iterations", "-3", "--out", "x"], ["lds"], ["widetree", "--correct-rotation", "--out", "x"],
    ["lds", "--linearization", "jacfwd", "--out", "x"], ["helicopter", "--linearization", "exact", "--out", "x"],
    ["widetree", "--optimizer", "bfgs", "--out", "x"], ["lds", "--out", "x", "--bogus"],
])
def test_cli_rejects_bad_input_with_one_line(argv, capsys):
  with pytest.raises(SystemExit) as e:
    _script().parse_args(argv)
  assert e.value.code == 2
  err = capsys.readouterr().err
  assert err.count("\n") == 1 and "error:" in err and "Traceback" not in err


def test_run_domain_layout_and_claims():
  """JSON layout of run_domain, and the paper's claim: LAMPS-MM's weight goes to M^good, SysID's to M^bad."""
  from lazyrl.exact import experiments, report

  args = _script().parse_args(["widetree", "--seeds", "4", "--iterations", "60", "--out", "unused"])
  assert (args.domain, args.seeds, args.iterations) == ("widetree", 4, 60)
  res = experiments.run_domain("widetree", [4, 5, 6, 7], 60)
  assert res["domain"] == "widetree" and res["seeds"] == [4, 5, 6, 7] and res["samples"] == list(range(0, 183, 3))
  assert set(res["series"]) == {f"{a}/{m}" for a in W.ALGOS for m in W.METRICS}
  for v in res["series"].values():
    assert len(v) == 4 and all(len(row) == 61 for row in v)
  assert res["expert"]["real_cost"] == pytest.approx(0.3)
  assert "LAMPS-MM" in report.summary_table(res)
  s = {k: np.asarray(v) for k, v in res["series"].items()}
  for a in W.ALGOS:
    np.testing.assert_allclose(s[f"{a}/p_good"][:, 0], 0.5)
    np.testing.assert_allclose(s[f"{a}/p_good"] + s[f"{a}/p_bad"], 1.0, atol=1e-12)
  assert np.all(s["lamps-mm/p_good"][:, -1] > 0.5) and s["lamps-mm/p_good"][:, -1].mean() > 0.7
  assert np.all(s["sysid/p_good"][:, -1] < 1e-3)
