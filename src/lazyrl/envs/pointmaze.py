"""PointMaze-large (D4RL ``maze2d-large-v1``) rebuilt on MJX.

A point mass (a sphere of radius 0.1 on two slide joints, x and y) is pushed by a 2-D force
``100 * clip(action, -1, 1)`` through the 9x12 large maze; the maze walls are MJX box geoms built
from the layout string (adjacent wall cells merged into larger boxes, which is the same solid).
Grid coordinates are physical coordinates: the cell in row ``r``, column ``c`` is the unit square
centred at ``(x, y) = (r, c)``, so an observation ``[x, y, vx, vy]`` reads directly as a (row,
column) position. Physics (as D4RL): timestep 0.01, Euler, no gravity, joint damping 1, one physics
step per env step, frictionless contacts (condim 1), the sphere's mass from density 1000
(4.19 kg); velocities are clipped to [-5, 5] after every step. Contact margin is 0 (D4RL: 0.002):
MJX's sphere-box collision reports no contact before the shapes touch, so with a margin the
contact would switch on and off every step at rest against a wall; with margin 0 MJX matches
MuJoCo's C engine step for step (checked in ``tests/test_pointmaze.py``).

Task: start at a uniformly random free cell centre + U(-0.1, 0.1) per axis with velocity
N(0, 0.1^2); sparse reward 1 when the position is within 0.5 of the goal cell centre (row 7,
column 9); never terminates (the 800-step time limit is ``EnvSpec.episode_length``, handled by the
engine). An evaluation episode is a success when its return is > 0 (:func:`is_success`).

See ``docs/pointmaze.md`` for how this matches and differs from D4RL.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from brax.base import Motion, Transform
from brax.envs.base import PipelineEnv, State
from brax.io import mjcf
from brax.mjx import base as brax_mjx_base
from brax.mjx import pipeline as brax_mjx_pipeline
from mujoco import mjx

from lazyrl.envs import registry

# Layout of D4RL's LARGE_MAZE: '#' wall, 'O' free, 'G' goal (free); row 0 at the top.
LARGE_MAZE = "\n".join([
    "############",
    "#OOOO#OOOOO#",
    "#O##O#O#O#O#",
    "#OOOOOO#OOO#",
    "#O####O###O#",
    "#OO#O#OOOOO#",
    "##O#O#O#O###",
    "#OO#OOO#OGO#",
    "############",
])

OBSERVATION_LAYOUT = "pointmaze-large:[x,y,vx,vy]"
EPISODE_LENGTH = 800
TIMESTEP = 0.01
GEAR = 100.0
JOINT_DAMPING = 1.0
MAX_VELOCITY = 5.0
BALL_RADIUS = 0.1
GOAL_RADIUS = 0.5          # sparse reward: 1 when |position - goal| <= GOAL_RADIUS
RESET_POSITION_NOISE = 0.1  # U(-0.1, 0.1) per axis around a free cell centre
RESET_VELOCITY_STD = 0.1    # N(0, 0.1^2) per axis


def parse_maze(layout: str = LARGE_MAZE) -> np.ndarray:
  """Layout string -> ``(rows, cols)`` bool array, True where the cell is a wall.

  Rows are separated by newlines (or D4RL's backslashes); ``#`` is a wall, ``O``, ``0``, space and
  ``G`` are free. Every row must have the same length.
  """
  lines = [ln for ln in layout.replace("\\", "\n").split("\n") if ln.strip("\r") != ""]
  if not lines or len({len(ln) for ln in lines}) != 1:
    raise ValueError("maze layout rows must be non-empty and of equal length")
  walls = np.zeros((len(lines), len(lines[0])), dtype=bool)
  for r, line in enumerate(lines):
    for c, tile in enumerate(line):
      if tile == "#":
        walls[r, c] = True
      elif tile not in "O0 G":
        raise ValueError(f"unknown maze tile {tile!r} at row {r}, column {c}")
  return walls


def goal_cell(layout: str = LARGE_MAZE) -> tuple[int, int]:
  """The (row, column) of the single ``G`` tile."""
  lines = [ln for ln in layout.replace("\\", "\n").split("\n") if ln.strip("\r") != ""]
  cells = [(r, c) for r, ln in enumerate(lines) for c, t in enumerate(ln) if t == "G"]
  if len(cells) != 1:
    raise ValueError(f"maze layout must have exactly one 'G' tile, found {len(cells)}")
  return cells[0]


def free_cells(layout: str = LARGE_MAZE) -> np.ndarray:
  """``(n, 2)`` int array of the free cells (goal included), row-major order."""
  return np.argwhere(~parse_maze(layout)).astype(np.int32)


WALLS = parse_maze(LARGE_MAZE)                 # (9, 12) bool
N_ROWS, N_COLS = WALLS.shape
GOAL_CELL = goal_cell(LARGE_MAZE)              # (7, 9)
GOAL = np.asarray(GOAL_CELL, dtype=np.float32)  # goal position in grid coordinates
FREE_CELLS = free_cells(LARGE_MAZE)            # (46, 2)


def wall_boxes(walls: np.ndarray) -> list[tuple[int, int, int, int]]:
  """Covers the wall cells with few axis-aligned rectangles of wall cells.

  Greedy: repeatedly take the all-wall rectangle covering the most not-yet-covered wall cells
  (rectangles may overlap; together they are exactly the wall cells). Returns inclusive
  ``(r0, c0, r1, c1)`` cell ranges, in a deterministic order.
  """
  rows, cols = walls.shape
  rects = []
  for r0 in range(rows):
    for c0 in range(cols):
      for r1 in range(r0, rows):
        for c1 in range(c0, cols):
          if walls[r0:r1 + 1, c0:c1 + 1].all():
            rects.append((r0, c0, r1, c1))
  uncovered = walls.copy()
  chosen = []
  while uncovered.any():
    best = max(rects, key=lambda b: (uncovered[b[0]:b[2] + 1, b[1]:b[3] + 1].sum(),
                                     -(b[2] - b[0] + 1) * (b[3] - b[1] + 1)))
    chosen.append(best)
    uncovered[best[0]:best[2] + 1, best[1]:best[3] + 1] = False
  return sorted(chosen)


def maze_xml(layout: str = LARGE_MAZE) -> str:
  """MJCF of the point mass in the maze described by ``layout`` (grid coordinates = world x, y).

  Only ball-wall pairs collide (the ball has contype 1 / conaffinity 0, walls contype 0 /
  conaffinity 1); there is no floor: gravity is off and the ball has no z degree of freedom.
  """
  walls = parse_maze(layout)
  boxes = []
  for i, (r0, c0, r1, c1) in enumerate(wall_boxes(walls)):
    cx, cy = (r0 + r1) / 2, (c0 + c1) / 2
    hx, hy = (r1 - r0 + 1) / 2, (c1 - c0 + 1) / 2
    boxes.append(
        f'    <geom name="wall{i}" type="box" pos="{cx:g} {cy:g} 0" size="{hx:g} {hy:g} 0.2" '
        f'contype="0" conaffinity="1" rgba=".7 .5 .3 1"/>')
  walls_xml = "\n".join(boxes)
  return f"""<mujoco model="pointmaze">
  <compiler inertiafromgeom="true" angle="radian"/>
  <option timestep="{TIMESTEP:g}" gravity="0 0 0" integrator="Euler" iterations="20"/>
  <default>
    <joint damping="{JOINT_DAMPING:g}" limited="false"/>
    <geom friction=".5 .1 .1" density="1000" margin="0" condim="1"/>
  </default>
  <worldbody>
    <body name="particle" pos="0 0 0">
      <geom name="particle_geom" type="sphere" size="{BALL_RADIUS:g}" contype="1" conaffinity="0" rgba="0 0 1 1"/>
      <joint name="ball_x" type="slide" pos="0 0 0" axis="1 0 0"/>
      <joint name="ball_y" type="slide" pos="0 0 0" axis="0 1 0"/>
    </body>
{walls_xml}
  </worldbody>
  <actuator>
    <motor joint="ball_x" ctrlrange="-1 1" ctrllimited="true" gear="{GEAR:g}"/>
    <motor joint="ball_y" ctrlrange="-1 1" ctrllimited="true" gear="{GEAR:g}"/>
  </actuator>
</mujoco>
"""


def distance_to_goal(obs: jax.Array) -> jax.Array:
  """Euclidean distance of the position ``obs[..., :2]`` to the goal cell centre."""
  return jnp.linalg.norm(obs[..., :2] - jnp.asarray(GOAL), axis=-1)


def sparse_reward(obs: jax.Array) -> jax.Array:
  """D4RL's sparse maze2d reward on an observation: 1.0 if within 0.5 of the goal, else 0.0."""
  return (distance_to_goal(obs) <= GOAL_RADIUS).astype(jnp.float32)


def dense_reward(obs: jax.Array) -> jax.Array:
  """D4RL's dense maze2d reward ``exp(-distance to goal)`` (not used by the registered task)."""
  return jnp.exp(-distance_to_goal(obs)).astype(jnp.float32)


def is_success(episode_return: jax.Array) -> jax.Array:
  """An evaluation episode succeeds when its (sparse) return is > 0 (docs/algorithm.md §1.5 step 6)."""
  return jnp.asarray(episode_return) > 0


def success_rate(episode_returns: jax.Array) -> jax.Array:
  """Fraction of episodes with return > 0."""
  return jnp.mean(is_success(episode_returns).astype(jnp.float32))


def in_wall(position: jax.Array, walls: np.ndarray = WALLS) -> jax.Array:
  """True where a position (grid coordinates, ``[..., 2]``) lies inside a wall cell or off the grid."""
  cell = jnp.floor(jnp.asarray(position) + 0.5).astype(jnp.int32)
  r, c = cell[..., 0], cell[..., 1]
  inside = (r >= 0) & (r < walls.shape[0]) & (c >= 0) & (c < walls.shape[1])
  w = jnp.asarray(walls)[jnp.clip(r, 0, walls.shape[0] - 1), jnp.clip(c, 0, walls.shape[1] - 1)]
  return ~inside | w


class PointMaze(PipelineEnv):
  """PointMaze-large on MJX: observation ``[x, y, vx, vy]``, action a 2-D force in [-1, 1].

  ``reset(rng)`` starts at a random free cell; ``step`` applies one physics step of 0.01 s, clips
  the velocity to [-5, 5] and returns the sparse reward of the new position. ``done`` is always 0.
  Metrics: ``distance_to_goal`` and ``at_goal`` (the reward) of the current state.
  """

  def __init__(self, backend: str = "mjx", **kwargs):
    if backend != "mjx":
      raise ValueError(f"pointmaze is simulated with MJX only; got backend {backend!r}")
    sys = mjcf.loads(maze_xml(LARGE_MAZE))
    super().__init__(sys=sys, backend=backend, n_frames=1, **kwargs)
    self._free_cells = jnp.asarray(FREE_CELLS, dtype=jnp.float32)

  @property
  def observation_size(self) -> int:
    return 4

  @property
  def action_size(self) -> int:
    return 2

  def _observe(self, pipeline_state):
    """Observation, reward and metrics of a pipeline state."""
    obs = self._get_obs(pipeline_state)
    reward = sparse_reward(obs)
    metrics = {"distance_to_goal": distance_to_goal(obs).astype(jnp.float32),
               "at_goal": reward}
    return obs, reward, metrics

  def pipeline_init(self, q: jax.Array, qd: jax.Array, act=None, ctrl=None):
    """Pipeline state at ``(q, qd)`` without a full ``mjx.forward``.

    Brax's MJX init runs ``mjx.forward`` (collision and constraint solve), which roughly doubles
    the compile time of every program holding a reset and a step. Nothing of it carries into the
    next step: ``mjx.step`` recomputes positions, contacts, forces and accelerations from
    ``qpos``/``qvel`` (the warm start stays zero, as after MuJoCo's ``mj_resetData``). So this
    computes the kinematics and body velocities only (``xpos``, ``xquat``, ``geom_xpos``, ...,
    brax's ``x``/``xd``); contacts, forces and accelerations of a reset state read as zeros until
    the first step. Same pytree as the states ``step`` returns.
    """
    del act, ctrl
    data = mjx.make_data(self.sys).replace(qpos=q, qvel=qd)
    data = mjx.com_vel(self.sys, mjx.com_pos(self.sys, mjx.kinematics(self.sys, data)))
    x = Transform(pos=data.xpos[1:], rot=data.xquat[1:])
    cvel = Motion(vel=data.cvel[1:, 3:], ang=data.cvel[1:, :3])
    offset = Transform.create(pos=data.xpos[1:, :] - data.subtree_com[self.sys.body_rootid[1:]])
    xd = offset.vmap().do(cvel)
    args = data.__dict__
    args["contact"] = brax_mjx_pipeline._reformat_contact(self.sys, data._impl.contact)  # pylint: disable=protected-access
    return brax_mjx_base.State(q=data.qpos, qd=data.qvel, x=x, xd=xd, **args)

  def reset_to(self, position: jax.Array, velocity: jax.Array | None = None) -> State:
    """A state at ``position`` (grid coordinates) with ``velocity`` (default 0); for tests/tools."""
    q = jnp.asarray(position, dtype=jnp.float32)
    qd = jnp.zeros(2, jnp.float32) if velocity is None else jnp.asarray(velocity, jnp.float32)
    ps = self.pipeline_init(q, qd)
    obs, reward, metrics = self._observe(ps)
    return State(pipeline_state=ps, obs=obs, reward=reward, done=jnp.zeros((), jnp.float32),
                 metrics=metrics)

  def reset(self, rng: jax.Array) -> State:
    k_cell, k_pos, k_vel = jax.random.split(rng, 3)
    idx = jax.random.randint(k_cell, (), 0, self._free_cells.shape[0])
    pos = self._free_cells[idx] + jax.random.uniform(
        k_pos, (2,), minval=-RESET_POSITION_NOISE, maxval=RESET_POSITION_NOISE)
    vel = RESET_VELOCITY_STD * jax.random.normal(k_vel, (2,))
    return self.reset_to(pos, vel)

  def step(self, state: State, action: jax.Array) -> State:
    action = jnp.clip(jnp.asarray(action, jnp.float32), -1.0, 1.0)
    ps = self.pipeline_step(state.pipeline_state, action)
    qvel = jnp.clip(ps.qvel, -MAX_VELOCITY, MAX_VELOCITY)
    ps = ps.replace(qvel=qvel, qd=qvel)
    obs, reward, metrics = self._observe(ps)
    return state.replace(pipeline_state=ps, obs=obs, reward=reward,
                         done=jnp.zeros((), jnp.float32), metrics=metrics)

  def _get_obs(self, pipeline_state) -> jax.Array:
    return jnp.concatenate([pipeline_state.qpos, pipeline_state.qvel]).astype(jnp.float32)


def no_termination(next_obs: jax.Array) -> jax.Array:
  """Model rollouts in the maze never terminate (docs/algorithm.md §1.1)."""
  return jnp.zeros((), dtype=bool)


def make(backend: str = "mjx") -> PointMaze:
  """The registered constructor: PointMaze-large on ``backend`` (only ``"mjx"``)."""
  return PointMaze(backend=backend)


registry.register(registry.EnvSpec(
    name="pointmaze", make=make, termination=no_termination, observation_size=4, action_size=2,
    episode_length=EPISODE_LENGTH, backends=("mjx",), observation_layout=OBSERVATION_LAYOUT,
    reports_success=True))
