"""Helicopter hover domain (docs/algorithm.md Part 2, §2.1–2.3), pure JAX.

State x ∈ R¹²: NED velocity (0:3), NED position (3:6), body rates (6:9), orientation as an
axis-angle vector (9:12). Action u ∈ R⁴. Parameters θ ∈ R²⁰ (docs/algorithm.md §2.1).

The default dynamics reproduce the authors' code exactly, including its two quirks (docs/algorithm.md §2.2):
the axis-angle → quaternion routine uses sin(|a|) instead of sin(|a|/2), and the orientation update
*adds* the composed rotation to the old axis-angle. ``correct_rotation=True`` switches to the
physically correct half-angle quaternion and replaces (not adds) the orientation; it is an extra,
never the default.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

STATE_DIM = 12
ACTION_DIM = 4
PARAM_DIM = 20
NOISE_DIM = 6
DT = 0.05
HORIZON = 100
CONTROL_LIMIT = 100.0  # `CONTROL_LIMITS = 1e2`: elementwise clip inside the dynamics only
NOISE_SCALE = 0.1  # real-world noise 0.1·N(0, I₆) on (F_NED, τ)
EARLY_STOP_NORM = 5.0  # early stop when |[x; u]| > 5 (docs/algorithm.md §2.3)

#: θ* of docs/algorithm.md §2.1: [m, Ixx, Iyy, Izz, Tx(3), Ty(3), Tz(3), Fx, Fy(2), Fz(3), g].
TRUE_PARAMS = np.array(
    [5.0, 0.3, 0.3, 0.3,
     0.0, -3.47 * 0.3, 13.20 * 0.3,
     0.0, -3.06 * 0.3, -9.21 * 0.3,
     0.0, -2.58 * 0.3, 14.84 * 0.3,
     -0.048 * 5,
     0.0, -0.12 * 5,
     -9.81 * 5, -0.0005 * 5, -27.5 * 5,
     9.81],
    dtype=np.float64,
)


def quat_multiply(l, r):
  """Hamilton product l ⊗ r of quaternions stored [x, y, z, w] (docs/algorithm.md §2.2)."""
  lx, ly, lz, lw = l[..., 0], l[..., 1], l[..., 2], l[..., 3]
  rx, ry, rz, rw = r[..., 0], r[..., 1], r[..., 2], r[..., 3]
  return jnp.stack(
      [lw * rx + lx * rw + ly * rz - lz * ry,
       lw * ry - lx * rz + ly * rw + lz * rx,
       lw * rz + lx * ry - ly * rx + lz * rw,
       lw * rw - lx * rx - ly * ry - lz * rz],
      axis=-1,
  )


def quat_conjugate(q):
  """[−q_x, −q_y, −q_z, q_w]."""
  return q * jnp.array([-1.0, -1.0, -1.0, 1.0], dtype=q.dtype)


def rotate_vector(v, q):
  """vec(q ⊗ [v, 0] ⊗ conj(q)) (docs/algorithm.md §2.2 `rotate`)."""
  vq = jnp.concatenate([v, jnp.zeros(v.shape[:-1] + (1,), v.dtype)], axis=-1)
  return quat_multiply(quat_multiply(q, vq), quat_conjugate(q))[..., :3]


def express_in_frame(v, q):
  """rotate(v, conj(q)): a world vector expressed in the body frame (docs/algorithm.md §2.2)."""
  return rotate_vector(v, quat_conjugate(q))


def quat_from_axis_angle(a, correct: bool = False):
  """Axis-angle → quaternion [x, y, z, w] (docs/algorithm.md §2.2).

  Faithful (default, the batched routine the original dynamics call): θ = |a|; q_v = a/2 if θ < 1e-4
  else (a/θ)·sin(θ); q_w = sqrt(1 − |q_v|²). ``correct=True`` uses sin(θ/2) and q_w = cos(θ/2).
  """
  sq = jnp.sum(a * a, axis=-1, keepdims=True)
  small = sq < 1e-8  # θ < 1e-4
  theta = jnp.sqrt(jnp.where(small, 1.0, sq))  # safe: no NaN gradient at a = 0
  angle = theta / 2 if correct else theta
  qv = jnp.where(small, a / 2, a / theta * jnp.sin(angle))
  qw = jnp.sqrt(jnp.maximum(1.0 - jnp.sum(qv * qv, axis=-1, keepdims=True), 0.0))
  if correct:
    qw = jnp.where(small, qw, jnp.cos(angle))
  return jnp.concatenate([qv, qw], axis=-1)


def axis_angle_from_quat(q, correct: bool = False):
  """Quaternion → axis-angle (docs/algorithm.md §2.2): φ = 2·arcsin(|q_v|); 0 if φ < 1e-6 else q_v/|q_v|·φ.

  ``correct=True`` takes the shortest rotation (q ← −q when q_w < 0) and φ = 2·atan2(|q_v|, q_w).
  """
  if correct:
    q = jnp.where(q[..., 3:4] < 0, -q, q)
  qv = q[..., :3]
  sq = jnp.sum(qv * qv, axis=-1, keepdims=True)
  zero = sq <= 0.0
  n = jnp.sqrt(jnp.where(zero, 1.0, sq))
  if correct:
    phi = 2.0 * jnp.arctan2(n, q[..., 3:4])
  else:
    phi = 2.0 * jnp.arcsin(jnp.minimum(n, 1.0))
  zero = zero | (phi < 1e-6)
  return jnp.where(zero, 0.0, qv / n * phi)


def step(state, action, params, dt: float = DT, noise=None, correct_rotation: bool = False):
  """One explicit-Euler step x' = f(x, u; θ) of docs/algorithm.md §2.2 (items 1–5), pure JAX.

  ``noise`` (6,) is added to (F_NED, τ) (the real world draws it as 0.1·N(0, I₆)); ``None`` is
  the noise-free model. Controls are clipped to ±100 inside the dynamics only.
  """
  p = params
  u = jnp.clip(action, -CONTROL_LIMIT, CONTROL_LIMIT)
  v, pos, w, a = state[0:3], state[3:6], state[6:9], state[9:12]
  q = quat_from_axis_angle(a, correct_rotation)
  vb = express_in_frame(v, q)
  f_body = jnp.stack([p[13] * vb[0], p[14] + p[15] * vb[1], p[16] + p[17] * vb[2] + p[18] * u[3]])
  gravity = jnp.zeros(3, state.dtype).at[2].set(p[0] * p[19])
  f_ned = rotate_vector(f_body, q) + gravity
  torque = jnp.stack([p[4] + p[5] * w[0] + p[6] * u[0],
                      p[7] + p[8] * w[1] + p[9] * u[1],
                      p[10] + p[11] * w[2] + p[12] * u[2]])
  if noise is not None:
    f_ned = f_ned + noise[0:3]
    torque = torque + noise[3:6]
  v_next = v + dt * f_ned / p[0]
  w_next = w + dt * torque / p[1:4]
  pos_next = pos + dt * v
  composed = quat_multiply(q, quat_from_axis_angle(w * dt, correct_rotation))
  if correct_rotation:
    a_next = axis_angle_from_quat(composed, correct=True)
  else:
    a_next = a + axis_angle_from_quat(composed)  # the original's additive update (docs/algorithm.md §2.2 step 5)
  return jnp.concatenate([v_next, pos_next, w_next, a_next])


def stage_cost(x, u):
  """c(x, u) = 0.5·[x;1]ᵀI₁₃[x;1] + 0.5·uᵀu = 0.5|x|² + 0.5 + 0.5|u|² (docs/algorithm.md §2.3; u unclipped)."""
  return 0.5 * jnp.sum(x * x) + 0.5 + 0.5 * jnp.sum(u * u)


def terminal_cost(x):
  """0.5|x_H|² + 0.5 (docs/algorithm.md §2.3)."""
  return 0.5 * jnp.sum(x * x) + 0.5


def sample_noise(key, shape=()):
  """Real-world process noise 0.1·N(0, I₆) (`get_hover_noise`), shape ``shape + (6,)``."""
  dtype = jnp.zeros(()).dtype
  return NOISE_SCALE * jax.random.normal(key, shape + (NOISE_DIM,), dtype)


def nominal_params(key):
  """Initial model θ_nom = θ* + U[0, 1)²⁰ (docs/algorithm.md §2.7)."""
  theta = jnp.asarray(TRUE_PARAMS)
  return theta + jax.random.uniform(key, (PARAM_DIM,), theta.dtype)
