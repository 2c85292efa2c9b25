"""PointMaze-large on MJX and its waypoint-controller exploration data.

CPU-sized: two compiled programs in all (rollouts: the controller from every free cell plus
constant pushes against walls, batched together; the data stream), each compiled once.
"""
from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from lazyrl.datasets import maze_waypoints as me
from lazyrl.datasets import by_name
from lazyrl.datasets import format as exploration
from lazyrl.envs import pointmaze as pm
from lazyrl.envs import registry
from lazyrl.errors import ExplorationError

PUSH_STEPS = 200
# (start position, constant action): pushes into walls at full force, and still starts near the goal.
SCENARIOS = [
    ((1.0, 1.0), (-1.0, 0.0)),    # 0: into the top border
    ((1.0, 1.0), (0.0, -1.0)),    # 1: into the left border
    ((1.0, 1.0), (-1.0, -1.0)),   # 2: into the corner
    ((1.0, 6.0), (0.0, 1.0)),     # 3: 4 cells of run-up, hits the right border at top speed
    ((1.0, 1.0), (1.0, 0.0)),     # 4: down column 1, hits the wall cell (6, 1) at speed
    ((1.0, 4.0), (0.0, 1.0)),     # 5: into the interior wall cell (1, 5)
    ((3.0, 2.0), (-1.0, 0.0)),    # 6: into the interior wall cell (2, 2)
    ((5.0, 4.0), (0.0, -1.0)),    # 7: into the interior wall (5, 3)
    ((7.0, 9.0), (0.0, 0.0)),     # 8: resting on the goal
    ((7.0, 9.45), (0.0, 0.0)),    # 9: 0.45 from the goal: rewarded
    ((7.0, 9.55), (0.0, 0.0)),    # 10: 0.55 from the goal: not rewarded
    ((7.0, 8.0), (0.0, 0.0)),     # 11: the next cell: not rewarded
]


@pytest.fixture(scope="module")
def env():
  return pm.make("mjx")


@pytest.fixture(scope="module")
def rollouts():
  """One compiled program for the physics and controller tests: 800 steps of the controller toward
  the goal from every free cell centre, and of every SCENARIO's constant action."""
  n = len(pm.FREE_CELLS)
  starts = np.concatenate([pm.FREE_CELLS.astype(np.float32),
                           np.asarray([s for s, _ in SCENARIOS], np.float32)])
  actions = np.concatenate([np.zeros((n, 2), np.float32),
                            np.asarray([a for _, a in SCENARIOS], np.float32)])
  controlled = np.arange(len(starts)) < n
  out = me.rollout_to_target(starts, pm.GOAL, jax.random.PRNGKey(1), steps=pm.EPISODE_LENGTH,
                             actions=actions, controlled=controlled)
  out = jax.tree.map(np.asarray, out)
  return ({k: v[:n] for k, v in out.items()},
          {"obs": out["observations"][n:, :PUSH_STEPS], "rewards": out["rewards"][n:, :PUSH_STEPS],
           "done": out["dones"][n:, :PUSH_STEPS]})


@pytest.fixture(scope="module")
def pushes(rollouts):
  return rollouts[1]


# ---------------------------------------------------------------------------------------------
# Layout, model, registration (no MJX compile).

def test_layout_and_wall_geometry():
  assert pm.WALLS.shape == (9, 12)
  assert pm.GOAL_CELL == (7, 9) and not pm.WALLS[7, 9]
  assert len(pm.FREE_CELLS) == 46 and not pm.WALLS[pm.FREE_CELLS[:, 0], pm.FREE_CELLS[:, 1]].any()
  assert pm.WALLS[0].all() and pm.WALLS[-1].all() and pm.WALLS[:, 0].all() and pm.WALLS[:, -1].all()
  # The boxes cover exactly the wall cells.
  cover = np.zeros_like(pm.WALLS)
  for r0, c0, r1, c1 in pm.wall_boxes(pm.WALLS):
    assert pm.WALLS[r0:r1 + 1, c0:c1 + 1].all()
    cover[r0:r1 + 1, c0:c1 + 1] = True
  np.testing.assert_array_equal(cover, pm.WALLS)
  m = mujoco.MjModel.from_xml_string(pm.maze_xml())
  assert m.nq == 2 and m.nv == 2 and m.nu == 2
  assert m.opt.timestep == pytest.approx(0.01) and np.all(m.opt.gravity == 0)
  np.testing.assert_allclose(m.dof_damping, 1.0)
  np.testing.assert_allclose(m.actuator_gear[:, 0], 100.0)
  assert m.body_mass[1] == pytest.approx(1000 * 4 / 3 * np.pi * 0.1 ** 3)
  walls = [i for i in range(m.ngeom) if m.geom_type[i] == mujoco.mjtGeom.mjGEOM_BOX]
  assert len(walls) == len(pm.wall_boxes(pm.WALLS)) == m.ngeom - 1
  # Only ball-wall pairs can collide.
  for i in walls:
    for j in walls:
      assert not (m.geom_contype[i] & m.geom_conaffinity[j])
  with pytest.raises(ValueError, match="unknown maze tile"):
    pm.parse_maze("#X#")


def test_registration():
  spec = registry.get_env_spec("pointmaze")
  assert (spec.observation_size, spec.action_size, spec.episode_length) == (4, 2, 800)
  assert spec.backends == ("mjx",) and spec.reports_success
  assert spec.observation_layout == pm.OBSERVATION_LAYOUT
  assert not bool(spec.termination(jnp.asarray([7.0, 9.0, 0.0, 0.0])))
  with pytest.raises(ValueError, match="mjx"):
    registry.make_env("pointmaze", backend="generalized")
  import lazyrl  # pylint: disable=import-outside-toplevel
  config = lazyrl.make_config("pointmaze")
  assert config.env == "pointmaze" and config.episode_length == 800


def test_state_pytrees_match(env):
  """reset and step give the same pytree, shapes, dtypes and weak types (no double compile)."""
  key = jax.random.PRNGKey(0)
  s0 = jax.eval_shape(env.reset, key)
  s1 = jax.eval_shape(env.step, s0, jax.ShapeDtypeStruct((2,), jnp.float32))
  assert jax.tree.structure(s0) == jax.tree.structure(s1)
  sig = lambda t: [(x.shape, x.dtype, x.weak_type) for x in jax.tree.leaves(t)]
  assert sig(s0) == sig(s1)
  assert s0.obs.shape == (4,) and env.observation_size == 4 and env.action_size == 2


def test_reward_and_success_helpers():
  obs = jnp.asarray([[7.0, 9.0, 0, 0], [7.3, 9.4, 0, 0], [7.0, 9.51, 0, 0], [1.0, 1.0, 0, 0]])
  np.testing.assert_array_equal(np.asarray(pm.sparse_reward(obs)), [1, 1, 0, 0])
  np.testing.assert_allclose(np.asarray(pm.dense_reward(obs[:1])), [1.0])
  assert bool(pm.is_success(1.0)) and not bool(pm.is_success(0.0))
  assert float(pm.success_rate(jnp.asarray([0.0, 3.0, 0.0, 12.0]))) == 0.5
  np.testing.assert_array_equal(
      np.asarray(pm.in_wall(jnp.asarray([[1.0, 1.0], [0.4, 1.0], [0.6, 1.0], [-3.0, 1.0]]))),
      [False, True, False, True])


# ---------------------------------------------------------------------------------------------
# Physics.

def test_walls_stop_the_ball(pushes):
  pos = pushes["obs"][:, :, :2]
  assert not np.asarray(pm.in_wall(pos)).any(), "the ball's centre entered a wall cell"
  # It rests against the wall: centre at ~0.5 + radius from the wall cell's centre.
  r = pm.BALL_RADIUS
  final = pos[:, -1]
  assert final[0, 0] == pytest.approx(0.5 + r, abs=0.02)              # top border (row 0)
  assert final[1, 1] == pytest.approx(0.5 + r, abs=0.02)              # left border (column 0)
  np.testing.assert_allclose(final[2], [0.5 + r, 0.5 + r], atol=0.02)  # corner
  assert final[3, 1] == pytest.approx(10.5 - r, abs=0.02)             # right border, at speed
  assert final[4, 0] == pytest.approx(5.5 - r, abs=0.02)              # wall cell (6, 1)
  assert final[5, 1] == pytest.approx(4.5 - r, abs=0.02)              # wall cell (1, 5)
  assert final[6, 0] == pytest.approx(2.5 + r, abs=0.02)              # wall cell (2, 2)
  assert final[7, 1] == pytest.approx(3.5 + r, abs=0.02)              # wall cell (5, 3)
  # Full force along a free corridor reaches the velocity clip, never beyond.
  vel = pushes["obs"][:, :, 2:]
  assert np.abs(vel).max() <= pm.MAX_VELOCITY + 1e-6
  assert np.abs(vel[3, :, 1]).max() == pytest.approx(pm.MAX_VELOCITY)
  assert (pushes["done"] == 0).all()


def test_mjx_matches_mujoco_c(pushes):
  """The same pushes in MuJoCo's C engine (float64) follow the MJX trajectories, contacts included."""
  m = mujoco.MjModel.from_xml_string(pm.maze_xml())
  d = mujoco.MjData(m)
  for i in (2, 3, 4):
    start, action = SCENARIOS[i]
    mujoco.mj_resetData(m, d)
    d.qpos[:] = start
    traj = []
    for _ in range(PUSH_STEPS):
      d.ctrl[:] = action
      mujoco.mj_step(m, d)
      d.qvel[:] = np.clip(d.qvel, -pm.MAX_VELOCITY, pm.MAX_VELOCITY)
      traj.append(np.concatenate([d.qpos, d.qvel]))
    traj = np.asarray(traj)
    np.testing.assert_allclose(pushes["obs"][i, :, :2], traj[:, :2], atol=1e-4)
    np.testing.assert_allclose(pushes["obs"][i, :, 2:], traj[:, 2:], atol=2e-3)


def test_reward_at_goal(pushes):
  rew = pushes["rewards"]
  assert set(np.unique(rew)) <= {0.0, 1.0}
  assert (rew[8] == 1).all() and (rew[9] == 1).all()
  assert (rew[10] == 0).all() and (rew[11] == 0).all()
  assert (rew[:8] == 0).all()
  returns = rew.sum(axis=1)
  assert bool(pm.is_success(returns[8])) and not bool(pm.is_success(returns[11]))
  np.testing.assert_allclose(np.asarray(pm.distance_to_goal(pushes["obs"][8, -1])), 0.0, atol=1e-6)


# ---------------------------------------------------------------------------------------------
# Planner and controller.

def test_paths_are_shortest_and_valid():
  cells, lengths = me.path_table()
  dist = me.shortest_distances()
  assert dist.max() < me.Q_ITERATIONS  # every target is within the Q-iteration horizon
  np.testing.assert_array_equal(lengths, np.maximum(dist, 1))
  n = len(pm.FREE_CELLS)
  for i in range(n):
    for j in range(n):
      path = cells[i, j, :lengths[i, j]]
      assert tuple(path[-1]) == tuple(pm.FREE_CELLS[j])
      assert not pm.WALLS[path[:, 0], path[:, 1]].any()
      if i != j:
        steps = np.abs(np.diff(np.concatenate([pm.FREE_CELLS[i][None], path]), axis=0)).sum(1)
        assert (steps == 1).all()


def test_controller_reaches_goal_from_every_free_cell(rollouts):
  out = rollouts[0]
  solved, rew = out["solved"], out["rewards"]
  assert solved.shape == rew.shape == (len(pm.FREE_CELLS), pm.EPISODE_LENGTH)
  unsolved = [tuple(c) for c, ok in zip(pm.FREE_CELLS, solved.any(axis=1)) if not ok]
  assert not unsolved, f"the controller does not reach the goal from {unsolved}"
  assert (rew.sum(axis=1) > 0).all()
  assert not np.asarray(pm.in_wall(out["observations"][..., :2])).any()


# ---------------------------------------------------------------------------------------------
# Dataset.

@pytest.fixture(scope="module")
def small_dataset():
  return me.make_dataset(2500, seed=3)


def test_dataset_shape_and_metadata(small_dataset, tmp_path):
  arrays, meta = small_dataset
  n = 2500
  assert set(arrays) == set(exploration.KEYS)
  for k in ("observations", "next_observations"):
    assert arrays[k].shape == (n, 4) and arrays[k].dtype == np.float32
  assert arrays["actions"].shape == (n, 2) and np.abs(arrays["actions"]).max() <= 1.0
  assert arrays["rewards"].shape == (n,)
  assert arrays["terminals"].dtype == bool and not arrays["terminals"].any()
  assert arrays["timeouts"].dtype == bool and arrays["timeouts"].sum() >= 2
  # One continuous stream: every transition starts where the last one ended.
  np.testing.assert_array_equal(arrays["observations"][1:], arrays["next_observations"][:-1])
  # Rewards are the env's sparse reward of the next observation, fixed goal.
  np.testing.assert_array_equal(arrays["rewards"],
                                np.asarray(pm.sparse_reward(arrays["next_observations"])))
  assert not np.asarray(pm.in_wall(arrays["observations"][:, :2])).any()
  assert np.abs(arrays["observations"][:, 2:]).max() <= pm.MAX_VELOCITY + 1e-6
  # The stream starts from env.reset: a free cell centre + U(-0.1, 0.1), velocity N(0, 0.1^2).
  first = arrays["observations"][0]
  cell = np.round(first[:2]).astype(int)
  assert not pm.WALLS[cell[0], cell[1]]
  assert np.abs(first[:2] - cell).max() <= pm.RESET_POSITION_NOISE + 1e-6
  assert np.abs(first[2:]).max() < 0.5
  assert meta["env"] == "pointmaze" and meta["source"] == "waypoint-controller"
  assert meta["seed"] == 3 and meta["samples"] == n
  assert meta["observation_layout"] == registry.get_env_spec("pointmaze").observation_layout
  assert meta["dataset_episodes"] == n // 800
  np.testing.assert_allclose(meta["dataset_mean_episode_return"],
                             arrays["rewards"][:2400].reshape(3, 800).sum(1).mean())
  assert meta["reward_fraction"] == pytest.approx(float(arrays["rewards"].mean()))
  # The same seed gives the same prefix whatever the length; another seed another stream.
  prefix, _ = me.make_dataset(1000, seed=3)
  for k in exploration.KEYS:
    np.testing.assert_array_equal(prefix[k], arrays[k][:1000])
  other, _ = me.make_dataset(1000, seed=4)
  assert not np.array_equal(other["observations"], prefix["observations"])
  # Round trip through the dataset format (validates sizes and layout against the registry).
  path = tmp_path / "maze.npz"
  exploration.save_exploration(path, arrays, meta)
  back, back_meta = exploration.read_exploration_file(path, "pointmaze")
  assert back_meta["count"] == n and back_meta["checksum"]
  np.testing.assert_array_equal(back["observations"], arrays["observations"])


def test_default_dataset_path(tmp_path, monkeypatch):
  monkeypatch.setenv("LAZYRL_CACHE_DIR", str(tmp_path))
  with pytest.raises(ExplorationError, match="10000, 50000"):
    me.default_dataset_path(20000)
  path = me.default_dataset_path(None)
  assert os.path.dirname(path) == str(tmp_path)
  assert "10000" in os.path.basename(path) and f"seed{me.DEFAULT_SEED}" in os.path.basename(path)
  arrays, meta = exploration.read_exploration_file(path, "pointmaze")
  assert len(arrays["observations"]) == 10000 and meta["seed"] == me.DEFAULT_SEED
  mtime = os.path.getmtime(path)
  assert me.default_dataset_path(10000) == path and os.path.getmtime(path) == mtime  # cached
  with open(path, "r+b") as f:  # a damaged cache file is rebuilt
    f.truncate(100)
  assert me.default_dataset_path(10000) == path
  rebuilt, _ = exploration.read_exploration_file(path, "pointmaze")
  np.testing.assert_array_equal(rebuilt["observations"], arrays["observations"])
  loaded = by_name.load_exploration("pointmaze")
  assert len(loaded) == 10000 and loaded.env == "pointmaze"
