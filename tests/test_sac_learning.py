"""SAC (docs/algorithm.md §1.4) solves a trivial control task from a fixed buffer of random transitions."""
import jax
import jax.numpy as jnp
import numpy as np

import lazyrl
from lazyrl.engine import sac
from lazyrl.engine.networks import Networks


def test_sac_learns_to_drive_a_point_to_the_origin():
  """s' = clip(s + a/2, -1, 1), r = -s'^2, γ = 0.9: the optimal action pushes s towards 0."""
  cfg = lazyrl.make_config("halfcheetah", sac_hidden_size=64, sac_gamma=0.9, sac_lr=1e-3,
                           sac_alpha=0.02, sac_automatic_entropy_tuning=False, sac_batch_size=128,
                           actor_loss="sac")
  nets = Networks(1, 1, 64, deterministic=False)
  rng = np.random.default_rng(0)
  n = 4096
  s = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
  a = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
  s2 = np.clip(s + 0.5 * a, -1, 1)
  data = dict(obs=jnp.asarray(s), action=jnp.asarray(a), reward=jnp.asarray(-s2[:, 0] ** 2),
              next_obs=jnp.asarray(s2), done=jnp.zeros(n, bool))
  update = sac.make_update(cfg, nets)

  @jax.jit
  def train(state, key):
    def one(st, k):
      kb, ku = jax.random.split(k)
      idx = jax.random.randint(kb, (128,), 0, n)
      batch = {k_: v[idx] for k_, v in data.items()}
      return update(st, batch, batch, ku)
    return jax.lax.scan(one, state, jax.random.split(key, 3000))

  state = sac.init_sac(cfg, nets, jax.random.key(0))
  state, metrics = train(state, jax.random.key(1))
  test_s = jnp.linspace(-0.9, 0.9, 19)[:, None]
  act = np.asarray(nets.mean_action(state.actor_params, test_s))[:, 0]
  far = np.abs(np.asarray(test_s[:, 0])) > 0.3
  # far from the origin: push towards it, hard
  assert np.all(np.sign(act[far]) == -np.sign(np.asarray(test_s[far, 0]))), act
  assert np.all(np.abs(act[far]) > 0.5), act
  # near the origin: do not overshoot (|s + a/2| small)
  near = ~far
  assert np.all(np.abs(np.asarray(test_s[near, 0]) + 0.5 * act[near]) < 0.2), act
  assert int(state.updates) == 3000
  assert float(metrics["critic_loss"][-100:].mean()) < float(metrics["critic_loss"][:100].mean())
