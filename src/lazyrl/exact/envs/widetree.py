"""WideTree finite MDP and its two-model class (docs/algorithm.md §4.1), pure JAX.

States are 1-indexed as in the original (1 = root, 2/3 = its children, 4/5 = the parents of the
leaves, 6..N+5 = leaves, terminal); arrays indexed by state have N+6 entries (entry 0 unused).
Every tree — the real world and each model — is a :class:`Tree` of child pointers and leaf buckets,
sampled by the same :func:`step`. An episode is exactly 3 transitions.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

N_LEAVES = 100
SUCCESS_PROB = 0.7
ROOT = 1
NUM_BUCKETS = 4
EPISODE_LENGTH = 3


@struct.dataclass
class Tree:
  """Child pointers of a WideTree (real world or model). Fields are int32 arrays (stackable)."""

  left: jax.Array  # root's child for action 0
  right: jax.Array  # root's child for action 1
  first_parent: jax.Array  # successor of state 2
  second_parent: jax.Array  # successor of state 3
  buckets: jax.Array  # [4, N/4]: first_parent → buckets 0/1, second_parent → 2/3 (by action)


def num_states(n_leaves: int = N_LEAVES) -> int:
  """N + 5 states (1-indexed)."""
  return n_leaves + 5


def _tree(left, right, fp, sp, buckets):
  i = lambda v: jnp.asarray(v, jnp.int32)
  return Tree(i(left), i(right), i(fp), i(sp), jnp.asarray(buckets, jnp.int32))


def real_world(n_leaves: int = N_LEAVES) -> Tree:
  """Root → 2 (left) / 3 (right); 2 → 4, 3 → 5; leaves 6.. in 4 consecutive buckets of N/4."""
  return _tree(2, 3, 4, 5, jnp.arange(6, 6 + n_leaves).reshape(NUM_BUCKETS, -1))


def bad_model(n_leaves: int = N_LEAVES) -> Tree:
  """M^bad: the real world with the root's children swapped (left = 3, right = 2)."""
  real = real_world(n_leaves)
  return real.replace(left=real.right, right=real.left)


def good_model(key, n_leaves: int = N_LEAVES) -> Tree:
  """M^good: correct root, parents swapped (2 → 5, 3 → 4), leaves a random permutation of 6..N+5."""
  leaves = jax.random.permutation(key, jnp.arange(6, 6 + n_leaves))
  return _tree(2, 3, 5, 4, leaves.reshape(NUM_BUCKETS, -1))


def model_class(key, n_models: int = 2, n_leaves: int = N_LEAVES) -> Tree:
  """Stacked model class: index 0 = bad, 1..n_models−1 = good (one permutation each)."""
  goods = jax.vmap(lambda k: good_model(k, n_leaves))(jax.random.split(key, n_models - 1))
  bad = bad_model(n_leaves)
  return jax.tree.map(lambda b, g: jnp.concatenate([b[None], g]), bad, goods)


def step(tree: Tree, s, a, key):
  """Sample s' ~ tree(s, a) (docs/algorithm.md §4.1): at the root the intended child w.p. 0.7; 2 / 3 go to the
  parents; a parent goes to a uniform leaf of the bucket chosen by (parent, action). Leaves are
  terminal (s' = s)."""
  k_root, k_leaf = jax.random.split(key)
  intended = jnp.where(a == 0, tree.left, tree.right)
  other = jnp.where(a == 0, tree.right, tree.left)
  root_next = jnp.where(jax.random.uniform(k_root) < SUCCESS_PROB, intended, other)
  bucket = jnp.where(s == tree.first_parent, a, NUM_BUCKETS // 2 + a)
  leaf = tree.buckets[bucket, jax.random.randint(k_leaf, (), 0, tree.buckets.shape[1])]
  is_parent = (s == tree.first_parent) | (s == tree.second_parent)
  return jnp.select([s == ROOT, s == 2, s == 3, is_parent],
                    [root_next, tree.first_parent, tree.second_parent, leaf], s).astype(jnp.int32)


def cost(s, a):
  """c(s, a) = 1 if s = 2 else 0."""
  del a
  return (s == 2).astype(jnp.zeros(()).dtype)


def optimal_policy(tree: Tree, key, n_leaves: int = N_LEAVES):
  """`optimal_policy_and_values` (docs/algorithm.md §4.1): uniformly random actions everywhere except the root,
  which takes action 1 if the tree's left child is 2, else 0. Returns int32 [N+6] (by state)."""
  policy = jax.random.randint(key, (num_states(n_leaves) + 1,), 0, 2)
  return policy.at[ROOT].set(jnp.where(tree.left == 2, 1, 0)).astype(jnp.int32)


def values(n_leaves: int = N_LEAVES):
  """The values array of every model's policy (docs/algorithm.md §4.1): V(1) = 0.3, V(2) = 1, others 0 (by state)."""
  v = jnp.zeros(num_states(n_leaves) + 1, jnp.zeros(()).dtype)
  return v.at[ROOT].set(0.3).at[2].set(1.0)


def episode(tree: Tree, policy, key):
  """One 3-step episode from the root: (s [3], a [3], c [3], s' [3])."""

  def body(s, k):
    a = policy[s]
    s_next = step(tree, s, a, k)
    return s_next, (s, a, cost(s, a), s_next)

  _, out = jax.lax.scan(body, jnp.asarray(ROOT, jnp.int32), jax.random.split(key, EPISODE_LENGTH))
  return out


def classification_loss(tree: Tree, s, a, s_next, mask, key):
  """SysID's loss: mean over valid transitions of 1[ŝ' ≠ s'], one fresh ŝ' ~ tree(s, a) each (§4.2)."""
  s_hat = jax.vmap(lambda si, ai, k: step(tree, si, ai, k))(s, a, jax.random.split(key, s.shape[0]))
  err = (s_hat != s_next).astype(jnp.zeros(()).dtype)
  return jnp.sum(jnp.where(mask, err, 0.0)) / jnp.maximum(jnp.sum(mask), 1)


def value_moment_loss(tree: Tree, s, a, s_next, mask, value, key):
  """LAMPS-MM's loss: mean over valid transitions of |V(s') − V(ŝ')|, one fresh ŝ' each (§4.2)."""
  s_hat = jax.vmap(lambda si, ai, k: step(tree, si, ai, k))(s, a, jax.random.split(key, s.shape[0]))
  err = jnp.abs(value[s_next] - value[s_hat])
  return jnp.sum(jnp.where(mask, err, 0.0)) / jnp.maximum(jnp.sum(mask), 1)
