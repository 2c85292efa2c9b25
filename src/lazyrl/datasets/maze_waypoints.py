"""Exploration data ν for PointMaze-large: D4RL's waypoint controller, compiled with JAX.

How D4RL made ``maze2d-large-v1`` (``scripts/generation/generate_maze2d_datasets.py``,
``d4rl/pointmaze/waypoint_controller.py``), and how this module does it:

1. **Planner.** The free cells form a grid graph (4-neighbour moves plus "stay"; a move into a
   wall stays). For a target cell, Q-iteration (reward 1 in the target cell, 50 iterations,
   discount 0.99, D4RL's action order and argmax tie-break) gives a greedy path of cells from the
   start cell to the target (at most 100 cells, the start cell excluded, the target included).
   Here the Q-tables and paths of every (start, target) pair of free cells are computed once in
   JAX (:func:`q_tables`, :func:`path_table`) and looked up inside the jitted stream.
2. **Waypoints.** Every path cell but the target is jittered by ``-U(0, 0.2)`` per axis.
3. **PD tracking.** ``action = clip(10 (waypoint - position) - velocity, -1, 1)``; the controller
   moves on to the next waypoint when within 0.1 of the current one and the position changed by
   less than 0.1 in the last step; it reports "solved" when within 0.1 of the target cell centre.
   Data actions get Gaussian noise N(0, 0.5^2) and are clipped again (D4RL's ``--noisy``, the
   variant its maze2d rewards were relabelled from).
4. **Stream.** One continuous trajectory from one reset: when the controller reports solved or
   the segment counter reaches 800, a new random target (a free cell + U(-0.1, 0.1)) is drawn
   without resetting the ball; that transition is flagged in ``timeouts`` (``terminals`` are all
   False: nothing ever terminates).
5. **Rewards** are relabelled against the env's fixed goal with the sparse rule on the
   *next* observation, as the env's ``step`` rewards them (D4RL labelled ``observations[t]``, an
   off-by-one of its released files).

The whole stream is one ``lax.scan`` with the controller state in the carry, so 50000 samples
take seconds after compilation. Default datasets (10000 and 50000 samples) are made on first use
from a fixed seed and cached (:func:`default_dataset_path`).
"""
from __future__ import annotations

import functools
import os
import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from lazyrl.datasets.format import read_exploration_file, save_exploration
from lazyrl.envs import pointmaze as pm
from lazyrl.errors import ExplorationError
from lazyrl.util.cache import cache_dir

# Planner and controller constants (D4RL's WaypointController defaults).
Q_ITERATIONS = 50
DISCOUNT = 0.99
MAX_WAYPOINTS = 100
WAYPOINT_JITTER = 0.2
P_GAIN = 10.0
D_GAIN = -1.0
SOLVE_THRESHOLD = 0.1
VELOCITY_THRESHOLD = 0.1   # on the position change of the last step (D4RL's "vel")
ACTION_NOISE = 0.5         # std of the Gaussian action noise of the data stream
TARGET_NOISE = 0.1         # new targets: a free cell + U(-0.1, 0.1) per axis
SEGMENT_LENGTH = pm.EPISODE_LENGTH  # a new target after this many steps without success

# gridcraft's actions in (row, column) deltas, in its index order: NOOP, UP, DOWN, LEFT, RIGHT.
GRID_ACTIONS = np.array([[0, 0], [0, -1], [0, 1], [-1, 0], [1, 0]], dtype=np.int32)

DEFAULT_SAMPLES = 10000
VALID_SAMPLES = (10000, 50000)
DEFAULT_SEED = 0
DATASET_VERSION = "v1"
SOURCE = "waypoint-controller"


# ------------------------------------------------------------------------------------------------
# Grid graph, Q-iteration, paths.

def grid_transitions(walls: np.ndarray = pm.WALLS) -> np.ndarray:
  """``(cells, 5)`` next-cell table of the grid (flat index ``r * cols + c``).

  A move off the grid or into a wall stays (gridcraft's deterministic model with ``teps = 0``).
  """
  rows, cols = walls.shape
  nxt = np.zeros((rows * cols, len(GRID_ACTIONS)), dtype=np.int32)
  for r in range(rows):
    for c in range(cols):
      for a, (dr, dc) in enumerate(GRID_ACTIONS):
        rr, cc = r + dr, c + dc
        ok = 0 <= rr < rows and 0 <= cc < cols and not walls[rr, cc]
        nxt[r * cols + c, a] = rr * cols + cc if ok else r * cols + c
  return nxt


def q_iteration(transitions: jax.Array, target: jax.Array, iterations: int = Q_ITERATIONS,
                discount: float = DISCOUNT) -> jax.Array:
  """Q-iteration on the grid for one target cell (flat index): ``(cells, 5)`` Q-values.

  ``Q <- R(s) + discount * max_a' Q(next(s, a), a')`` from ``Q = 0``, with ``R(s) = 1`` in the
  target cell (D4RL ``q_iteration.q_iteration``, ``ent_wt = 0``).
  """
  n_cells, n_actions = transitions.shape
  reward = (jnp.arange(n_cells) == target).astype(jnp.float32)[:, None]

  def backup(q, _):
    v = jnp.max(q, axis=1)
    return reward + discount * v[transitions], None

  q, _ = jax.lax.scan(backup, jnp.zeros((n_cells, n_actions), jnp.float32), None, iterations)
  return q


def greedy_path(transitions: jax.Array, q: jax.Array, start: jax.Array, target: jax.Array,
                max_len: int = MAX_WAYPOINTS) -> tuple[jax.Array, jax.Array]:
  """Greedy rollout of ``q`` from ``start``: ``(cells (max_len,), length)``.

  As D4RL: step ``argmax q[s]`` at most ``max_len`` times, record every new cell, stop after the
  target. Entries past ``length`` repeat the last cell.
  """
  def body(carry, _):
    s, done, length = carry
    ns = transitions[s, jnp.argmax(q[s])]
    ns = jnp.where(done, s, ns)
    length = length + (~done).astype(jnp.int32)
    done = done | (ns == target)
    return (ns, done, length), ns

  (_, _, length), cells = jax.lax.scan(
      body, (start, jnp.zeros((), bool), jnp.zeros((), jnp.int32)), None, max_len)
  return cells, length


@functools.lru_cache(maxsize=None)
def q_tables() -> np.ndarray:
  """``(n_free, cells, 5)`` Q-tables, one per free target cell (order of ``pm.FREE_CELLS``)."""
  with jax.ensure_compile_time_eval():  # concrete even when first called inside a trace
    trans = jnp.asarray(grid_transitions())
    targets = jnp.asarray(pm.FREE_CELLS[:, 0] * pm.N_COLS + pm.FREE_CELLS[:, 1])
    return np.asarray(jax.jit(jax.vmap(lambda t: q_iteration(trans, t)))(targets))


@functools.lru_cache(maxsize=None)
def path_table() -> tuple[np.ndarray, np.ndarray]:
  """Greedy paths of every (start, target) pair of free cells.

  Returns ``cells (n_free, n_free, MAX_WAYPOINTS, 2)`` int32 (row, column) and
  ``lengths (n_free, n_free)`` int32; ``[i, j]`` is the path from free cell ``i`` to free cell
  ``j`` (the start cell excluded, the target included; ``[i, i]`` is just the target).
  """
  q = q_tables()
  with jax.ensure_compile_time_eval():
    trans = jnp.asarray(grid_transitions())
    flat = jnp.asarray(pm.FREE_CELLS[:, 0] * pm.N_COLS + pm.FREE_CELLS[:, 1])

    def one(start, target, qt):
      return greedy_path(trans, qt, start, target)

    per_target = jax.vmap(one, in_axes=(None, 0, 0))           # over targets
    all_pairs = jax.vmap(per_target, in_axes=(0, None, None))  # over starts
    cells, lengths = jax.jit(all_pairs)(flat, flat, jnp.asarray(q))
    cells = np.asarray(cells)
  rc = np.stack([cells // pm.N_COLS, cells % pm.N_COLS], axis=-1).astype(np.int32)
  return rc, np.asarray(lengths, dtype=np.int32)


def cell_to_free_index() -> np.ndarray:
  """``(rows, cols)`` int32: index into ``pm.FREE_CELLS`` of each cell, -1 for walls."""
  idx = -np.ones(pm.WALLS.shape, dtype=np.int32)
  idx[pm.FREE_CELLS[:, 0], pm.FREE_CELLS[:, 1]] = np.arange(len(pm.FREE_CELLS), dtype=np.int32)
  return idx


def shortest_distances() -> np.ndarray:
  """``(n_free, n_free)`` grid shortest-path lengths between free cells (BFS; for checks)."""
  free = [tuple(c) for c in pm.FREE_CELLS]
  index = {c: i for i, c in enumerate(free)}
  out = np.full((len(free), len(free)), -1, dtype=np.int32)
  for i, s in enumerate(free):
    out[i, i] = 0
    frontier = [s]
    while frontier:
      nxt = []
      for r, c in frontier:
        for dr, dc in GRID_ACTIONS[1:]:
          n = (r + dr, c + dc)
          if n in index and out[i, index[n]] < 0:
            out[i, index[n]] = out[i, index[(r, c)]] + 1
            nxt.append(n)
      frontier = nxt
  return out


# ------------------------------------------------------------------------------------------------
# The waypoint controller (pure JAX; its state is carried through a scan).

class Controller(NamedTuple):
  """State of D4RL's WaypointController."""

  target: jax.Array     # (2,) int32 target cell the waypoints lead to; -1000 before the first
  waypoints: jax.Array  # (MAX_WAYPOINTS, 2) float32
  length: jax.Array     # () int32 number of valid waypoints
  index: jax.Array      # () int32 current waypoint
  prev_loc: jax.Array   # (2,) float32 position at the previous call


def init_controller() -> Controller:
  return Controller(target=jnp.full((2,), -1000, jnp.int32),
                    waypoints=jnp.zeros((MAX_WAYPOINTS, 2), jnp.float32),
                    length=jnp.ones((), jnp.int32), index=jnp.zeros((), jnp.int32),
                    prev_loc=jnp.zeros((2,), jnp.float32))


def _gridify(x: jax.Array) -> jax.Array:
  return jnp.round(x).astype(jnp.int32)


def controller_action(ctrl: Controller, position: jax.Array, velocity: jax.Array,
                      target: jax.Array, key: jax.Array) -> tuple[Controller, jax.Array, jax.Array]:
  """One call of ``WaypointController.get_action``: ``(new state, action, solved)``.

  ``target`` is the continuous target position (gridified to its cell); when its cell differs
  from the controller's, a new jittered waypoint path is looked up from the current cell (using
  ``key`` for the jitter). The action is clipped to [-1, 1] and carries no exploration noise.
  """
  paths, lengths = path_table()
  paths, lengths = jnp.asarray(paths), jnp.asarray(lengths)
  free_index = jnp.asarray(cell_to_free_index())

  # New target? Plan from the current cell (D4RL: _new_target).
  tcell = _gridify(target)
  new = jnp.any(tcell != ctrl.target)
  scell = _gridify(position)
  si = free_index[scell[0], scell[1]]
  ti = free_index[tcell[0], tcell[1]]
  cells = paths[si, ti].astype(jnp.float32)
  length = lengths[si, ti]
  jitter = jax.random.uniform(key, cells.shape) * WAYPOINT_JITTER
  jitter = jitter * (jnp.arange(MAX_WAYPOINTS) < length - 1)[:, None]
  planned = Controller(target=tcell, waypoints=cells - jitter, length=length,
                       index=jnp.zeros((), jnp.int32), prev_loc=scell.astype(jnp.float32))
  ctrl = jax.tree.map(lambda a, b: jnp.where(new, a, b), planned, ctrl)

  # PD tracking (D4RL: get_action).
  tgt = ctrl.target.astype(jnp.float32)
  dist = jnp.linalg.norm(position - tgt)
  moved = jnp.linalg.norm(ctrl.prev_loc - position)
  not_solved = (dist >= SOLVE_THRESHOLD) | (moved >= VELOCITY_THRESHOLD)
  waypoint = jnp.where(not_solved, ctrl.waypoints[ctrl.index], tgt)
  action = P_GAIN * (waypoint - position) + D_GAIN * velocity
  advance = (not_solved & (jnp.linalg.norm(position - waypoint) < SOLVE_THRESHOLD)
             & (moved < VELOCITY_THRESHOLD))
  index = jnp.minimum(ctrl.index + advance.astype(jnp.int32), ctrl.length - 1)
  ctrl = ctrl._replace(index=index, prev_loc=position)
  return ctrl, jnp.clip(action, -1.0, 1.0), ~not_solved


# ------------------------------------------------------------------------------------------------
# Streams.

@functools.lru_cache(maxsize=None)
def _env() -> pm.PointMaze:
  with jax.ensure_compile_time_eval():
    return pm.make("mjx")


def _random_target(key: jax.Array) -> jax.Array:
  k_cell, k_noise = jax.random.split(key)
  free = jnp.asarray(pm.FREE_CELLS, jnp.float32)
  cell = free[jax.random.randint(k_cell, (), 0, free.shape[0])]
  return cell + jax.random.uniform(k_noise, (2,), minval=-TARGET_NOISE, maxval=TARGET_NOISE)


CHUNK = 1000  # the stream is made in jitted pieces of this many steps (one compile for all sizes)


class _Stream(NamedTuple):
  """Carry of the data stream between chunks."""

  state: Any            # brax State of the env
  ctrl: Controller
  target: jax.Array     # (2,) continuous target position (env._target in D4RL)
  ts: jax.Array         # () int32 steps since the target was drawn
  t: jax.Array          # () int32 steps since the start of the stream


def _zeros_like_shapes(tree):
  return jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), tree)


@jax.jit
def _stream_chunk(carry: _Stream, key: jax.Array, action_noise: jax.Array
                  ) -> tuple[_Stream, dict[str, jax.Array]]:
  """``CHUNK`` steps of the data stream; when ``carry.t == 0`` the stream starts from a reset.

  Step ``t`` uses ``fold_in(key, t)``, so a stream's prefix does not depend on its length.
  """
  env = _env()
  k_target, k_reset, k_steps = jax.random.split(key, 3)
  first = carry.t == 0
  start = _Stream(state=env.reset(k_reset), ctrl=init_controller(),
                  target=_random_target(k_target), ts=jnp.zeros((), jnp.int32),
                  t=jnp.zeros((), jnp.int32))
  carry = jax.tree.map(lambda a, b: jnp.where(first, a, b), start, carry)

  def step(c: _Stream, _):
    k_plan, k_noise, k_new = jax.random.split(jax.random.fold_in(k_steps, c.t), 3)
    obs = c.state.obs
    ctrl, action, solved = controller_action(c.ctrl, obs[:2], obs[2:], c.target, k_plan)
    action = jnp.clip(action + action_noise * jax.random.normal(k_noise, (2,)), -1.0, 1.0)
    done = solved | (c.ts >= SEGMENT_LENGTH)
    state = env.step(c.state, action)
    target = jnp.where(done, _random_target(k_new), c.target)
    ts = jnp.where(done, 0, c.ts + 1)
    out = {"observations": obs, "actions": action, "next_observations": state.obs,
           "timeouts": done, "solved": solved}
    return _Stream(state=state, ctrl=ctrl, target=target, ts=ts, t=c.t + 1), out

  return jax.lax.scan(step, carry, None, CHUNK)


def _stream(key: jax.Array, samples: int, action_noise: float) -> dict[str, np.ndarray]:
  """The data stream: one reset, then ``samples`` controller steps with random targets."""
  env = _env()
  path_table()  # planner tables: concrete constants of the traced stream
  carry = _Stream(state=_zeros_like_shapes(jax.eval_shape(env.reset, key)),
                  ctrl=init_controller(), target=jnp.zeros((2,), jnp.float32),
                  ts=jnp.zeros((), jnp.int32), t=jnp.zeros((), jnp.int32))
  pieces = []
  for _ in range(-(-samples // CHUNK)):
    carry, out = _stream_chunk(carry, key, jnp.float32(action_noise))
    pieces.append(jax.tree.map(np.asarray, out))
  return {k: np.concatenate([p[k] for p in pieces])[:samples] for k in pieces[0]}


def rollout_to_target(starts: jax.Array, target: jax.Array, key: jax.Array,
                      steps: int = pm.EPISODE_LENGTH, action_noise: float = 0.0,
                      actions: jax.Array | None = None, controlled: jax.Array | None = None
                      ) -> dict[str, jax.Array]:
  """Controller rollouts toward a fixed ``target`` cell from each of ``starts`` (vmapped, jitted).

  Args:
    starts: ``(B, 2)`` start positions (grid coordinates), velocity 0.
    target: ``(2,)`` target position; the controller plans to its cell.
    key: waypoint jitter and action noise.
    steps: rollout length.
    action_noise: std of Gaussian noise added to the controller's actions (then clipped).
    actions, controlled: optional ``(B, 2)`` constant actions and ``(B,)`` bools; rows with
      ``controlled`` False apply their constant action instead of the controller's (physics
      checks batched into the same compiled program).
  Returns:
    ``observations (B, steps, 4)`` (the observation after each step), ``rewards (B, steps)``
    (the env's sparse reward, goal fixed), ``dones (B, steps)`` and ``solved (B, steps)`` (the
    controller's flag).
  """
  n = starts.shape[0]
  actions = jnp.zeros((n, 2), jnp.float32) if actions is None else actions
  controlled = jnp.ones((n,), bool) if controlled is None else controlled
  path_table()
  return _rollouts(jnp.asarray(starts, jnp.float32), jnp.asarray(target, jnp.float32), key,
                   steps, jnp.float32(action_noise), jnp.asarray(actions, jnp.float32),
                   jnp.asarray(controlled, bool))


@functools.partial(jax.jit, static_argnames=("steps",))
def _rollouts(starts, target, key, steps, action_noise, actions, controlled):
  env = _env()

  def one(start, k, fixed, use_ctrl):
    def step(carry, k):
      state, ctrl = carry
      k_plan, k_noise = jax.random.split(k)
      ctrl, action, solved = controller_action(ctrl, state.obs[:2], state.obs[2:], target, k_plan)
      action = jnp.clip(action + action_noise * jax.random.normal(k_noise, (2,)), -1.0, 1.0)
      action = jnp.where(use_ctrl, action, fixed)
      state = env.step(state, action)
      return (state, ctrl), (state.obs, state.reward, state.done, solved)

    carry = (env.reset_to(start), init_controller())
    _, out = jax.lax.scan(step, carry, jax.random.split(k, steps))
    return out

  obs, rew, done, solved = jax.vmap(one)(starts, jax.random.split(key, starts.shape[0]),
                                         actions, controlled)
  return {"observations": obs, "rewards": rew, "dones": done, "solved": solved}


# ------------------------------------------------------------------------------------------------
# Datasets.

def episode_returns(rewards: np.ndarray, window: int = pm.EPISODE_LENGTH) -> np.ndarray:
  """Returns of consecutive ``window``-step pieces of the stream (full pieces only; the whole
  stream when it is shorter than one window)."""
  rewards = np.asarray(rewards, dtype=np.float64)
  n = len(rewards) // window
  if n == 0:
    return rewards.sum(keepdims=True)
  return rewards[: n * window].reshape(n, window).sum(axis=1)


def segment_returns(rewards: np.ndarray, breaks: np.ndarray) -> np.ndarray:
  """Returns of the goal segments of the stream (a segment ends at a ``timeouts`` flag; a
  trailing unfinished segment counts too)."""
  rewards = np.asarray(rewards, dtype=np.float64)
  ends = list(np.flatnonzero(np.asarray(breaks)) + 1)
  if not ends or ends[-1] < len(rewards):
    ends.append(len(rewards))
  starts = [0] + ends[:-1]
  return np.array([rewards[a:b].sum() for a, b in zip(starts, ends)])


def make_dataset(samples: int, seed: int, action_noise: float = ACTION_NOISE
                 ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
  """Runs the waypoint-controller stream for ``samples`` steps from ``seed``.

  Returns ``(arrays, metadata)``: numpy arrays under the exploration-dataset keys
  (``observations, actions, next_observations, rewards, terminals, timeouts``) and a JSON-able
  metadata dict (env, source, seed, samples, action noise, the observation layout and dataset
  statistics: ``dataset_mean_episode_return`` over consecutive 800-step windows of the stream
  (``dataset_episodes`` of them), the per-goal-segment statistics, the fraction of rewarded
  transitions, the generation time).
  The first ``n`` transitions of a stream do not depend on ``samples`` (same seed, same prefix).
  The stream is always computed on the CPU backend (a few seconds), so that a seed names the
  same data on every machine.
  """
  samples = int(samples)
  if samples < 1:
    raise ExplorationError(f"samples must be a positive number of transitions, got {samples}")
  t0 = time.perf_counter()
  # Made on the CPU wherever it runs, so a seed gives the same stream on CPU and GPU machines.
  with jax.default_device(jax.local_devices(backend="cpu")[0]):
    out = _stream(jax.random.PRNGKey(int(seed)), samples, float(action_noise))
  seconds = time.perf_counter() - t0
  rewards = np.asarray(pm.sparse_reward(out["next_observations"]), dtype=np.float32)
  arrays = {
      "observations": out["observations"].astype(np.float32),
      "actions": out["actions"].astype(np.float32),
      "next_observations": out["next_observations"].astype(np.float32),
      "rewards": rewards,
      "terminals": np.zeros(samples, dtype=bool),
      "timeouts": out["timeouts"].astype(bool),
  }
  ep = episode_returns(rewards)
  seg = segment_returns(rewards, arrays["timeouts"])
  metadata = {
      "env": "pointmaze",
      "source": SOURCE,
      "seed": int(seed),
      "samples": samples,
      "version": DATASET_VERSION,
      "observation_layout": pm.OBSERVATION_LAYOUT,
      "action_noise": float(action_noise),
      "goal": [float(g) for g in pm.GOAL],
      "reward": "sparse: 1 if |next_observation[:2] - goal| <= 0.5",
      "dataset_mean_episode_return": float(ep.mean()),
      "dataset_episode_return_std": float(ep.std()),
      "dataset_episodes": int(len(ep)),
      "dataset_episode_definition": (
          f"consecutive {pm.EPISODE_LENGTH}-step windows of the stream (full windows only)"),
      "mean_segment_return": float(seg.mean()),
      "num_segments": int(len(seg)),
      "targets_reached": int(out["solved"].sum()),
      "segments_timed_out": int((out["timeouts"] & ~out["solved"]).sum()),
      "reward_fraction": float(rewards.mean()),
      "generation_seconds": round(seconds, 3),
  }
  return arrays, metadata


def dataset_filename(samples: int, seed: int = DEFAULT_SEED) -> str:
  return f"pointmaze-{SOURCE}-n{int(samples)}-seed{int(seed)}-{DATASET_VERSION}.npz"


def default_dataset_path(samples: int | None = None, seed: int = DEFAULT_SEED) -> str:
  """Path of a default pointmaze dataset (10000 or 50000 samples; None = 10000) of stream ``seed``.

  The file is made on first use from ``seed`` (:data:`DEFAULT_SEED` unless a run asks for one
  dataset per seed), written with ``save_exploration`` (checksummed) into :func:`cache_dir`, and
  reused afterwards; a cached file that fails to read (truncated, edited) or was made differently
  is rebuilt.
  """
  samples = DEFAULT_SAMPLES if samples is None else samples
  if samples not in VALID_SAMPLES:
    raise ExplorationError(
        f"no default pointmaze dataset of {samples} samples; valid sizes: "
        f"{', '.join(str(n) for n in VALID_SAMPLES)}")
  path = os.path.join(cache_dir(), dataset_filename(samples, seed))
  if os.path.exists(path):
    try:
      _, meta = read_exploration_file(path, "pointmaze")
      if (meta.get("samples") == samples and meta.get("seed") == int(seed)
          and meta.get("version") == DATASET_VERSION and meta.get("source") == SOURCE):
        return path
    except ExplorationError:
      pass
  arrays, meta = make_dataset(samples, int(seed))
  save_exploration(path, arrays, meta)
  return path
