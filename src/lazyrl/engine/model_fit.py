"""Fitting the ensemble: holdout split, bootstrap, minibatch Adam, early stopping, elites (docs/algorithm.md §1.3).

One call of :func:`fit` is mbrl-lib's ``train_model_and_save_model_and_data``: recompute the input
normalizer over the whole buffer, shuffle, hold out ``validation_ratio`` of it, train every member
on its own bootstrap of the rest (with replacement) epoch by epoch until no member's validation
MSE improves by more than ``improvement_threshold`` (relative) for ``patience`` epochs, restore the
best snapshot and pick the ``num_elites`` members with the lowest best score. Shapes are fixed by
the buffer's storage; the dynamic sizes are masks. Adam moments persist across calls.

An optional ``extra_loss`` (LAMPS-MM's value-moment loss, ``lazyrl.engine.mm``) is added to
the minibatch NLL; without it the fit is exactly the one above (same program, same numbers).
Validation scores, early stopping and elites always use the mean-prediction MSE.

The ensemble the epoch carries is a :class:`ModelState`: parameters, Adam moments, input
normalizer, elites and the config's log-variance bounds, with the predictions the fit, the
rollouts, the PDAM diagnostics and LAMPS-MM's loss make (``forward``, ``nll``, ``mse``,
``predict``, ``sample``).
"""
from __future__ import annotations

import functools
from typing import Any, Callable, Optional

import jax
import jax.numpy as jnp
import optax
from flax import struct

from lazyrl.engine import ensemble, replay
from lazyrl.util.jax_utils import tree_where


@struct.dataclass
class ModelState:
  """The ensemble as every part of the epoch uses it: the fit trains it, the rollouts sample from
  it, the PDAM diagnostics and LAMPS-MM's loss predict with it.

  ``params`` and ``opt_state`` (Adam moments, persisting across fits), the input ``normalizer``
  and the ``elites`` (from the last fit) are arrays; the log-variance bounds are static fields set
  once from the config (:func:`init_model`). The methods are the functions of
  :mod:`lazyrl.engine.ensemble` with these bound.
  """

  params: ensemble.Params
  opt_state: Any
  normalizer: ensemble.Normalizer
  elites: jax.Array  # (num_elites,) int32
  min_logvar: float = struct.field(pytree_node=False)
  max_logvar: float = struct.field(pytree_node=False)

  def forward(self, x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Every member's mean and log-variance for normalised inputs ``x`` (:func:`ensemble.forward`)."""
    return ensemble.forward(self.params, x, self.min_logvar, self.max_logvar)

  def nll(self, x: jax.Array, y: jax.Array, mask: jax.Array) -> jax.Array:
    """The Gaussian NLL summed over members (:func:`ensemble.nll_loss`)."""
    return ensemble.nll_loss(self.params, x, y, mask, self.min_logvar, self.max_logvar)

  def mse(self, x: jax.Array, y: jax.Array, mask: jax.Array) -> jax.Array:
    """Per-member MSE of the mean prediction: ``(E,)`` (:func:`ensemble.mse_score`)."""
    return ensemble.mse_score(self.params, x, y, mask, self.min_logvar, self.max_logvar)

  def predict(self, obs: jax.Array, action: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Every elite's mean and log-variance for every row of raw ``obs``, ``action``:
    ``(num_elites, B, obs + 1)`` each (:func:`ensemble.predict`)."""
    return ensemble.predict(self.params, self.normalizer, self.elites, obs, action,
                            self.min_logvar, self.max_logvar)

  def sample(self, obs: jax.Array, action: jax.Array, key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """One model step, ``(next_obs, reward)``, by ``random_model`` propagation over the elites
    (:func:`ensemble.sample_next`)."""
    return ensemble.sample_next(self.params, self.normalizer, self.elites, obs, action, key,
                                self.min_logvar, self.max_logvar)


def make_optimizer(config) -> optax.GradientTransformation:
  """``torch.optim.Adam(lr, weight_decay, eps=1e-8)``: L2 added to the gradient (not AdamW)."""
  return optax.chain(optax.add_decayed_weights(config.model_wd),
                     optax.scale_by_adam(eps=1e-8), optax.scale(-config.model_lr))


def init_model(config, key: jax.Array, obs_size: int, action_size: int) -> ModelState:
  """A fresh ensemble (:func:`ensemble.init_params`), identity normalizer, the first ``num_elites``
  members as elites and the config's log-variance bounds."""
  params = ensemble.init_params(key, config.ensemble_size, obs_size + action_size, obs_size + 1,
                                config.model_hidden_size, config.model_num_layers)
  return ModelState(params=params, opt_state=make_optimizer(config).init(params),
                    normalizer=ensemble.identity_normalizer(obs_size + action_size),
                    elites=jnp.arange(config.num_elites, dtype=jnp.int32),
                    min_logvar=config.model_min_logvar, max_logvar=config.model_max_logvar)


def random_order(key: jax.Array, n_valid: jax.Array, storage: int) -> jax.Array:
  """A uniformly random permutation of ``[0, n_valid)`` in the first ``n_valid`` slots."""
  u = jax.random.uniform(key, (storage,))
  return jnp.argsort(jnp.where(jnp.arange(storage) < n_valid, u, 2.0)).astype(jnp.int32)


def validation_width(config, storage: int) -> int:
  """Static number of validation slots of a fit over a ring of ``storage`` rows.

  ``⌊storage·validation_ratio⌋ + 1`` bounds the holdout; with ``validation_ratio == 0`` mbrl-lib
  scores the training rows, so every slot may be used.
  """
  return storage if config.validation_ratio == 0 else int(storage * config.validation_ratio) + 1


def holdout_split(config, n: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
  """The split of docs/algorithm.md §1.3 of the first ``n`` shuffled rows: ``(n_train, v_start, v_count)``.

  The last ``⌊n·validation_ratio⌋`` rows are the holdout; when it is empty, mbrl-lib scores on the
  training rows, so the validation rows are then ``[0, n_train)``."""
  n_val = jnp.floor(jnp.asarray(n).astype(jnp.float32) * config.validation_ratio).astype(jnp.int32)
  n_train = n - n_val
  return n_train, jnp.where(n_val > 0, n_train, 0), jnp.where(n_val > 0, n_val, n_train)


def num_minibatches(config, n_train: jax.Array) -> jax.Array:
  """Minibatches of one model epoch over ``n_train`` rows (the last one may be short)."""
  return (n_train + config.model_batch_size - 1) // config.model_batch_size


def holdout_score(model: ModelState, x: jax.Array, y: jax.Array, count: jax.Array, chunk: int) -> jax.Array:
  """Per-member MSE of the mean prediction over the first ``count`` of the validation rows ``x``/``y``: ``(E,)``.

  ``model.mse`` computed in ``ceil(count / chunk)`` contiguous chunks of ``chunk`` rows (a loop
  with a dynamic trip count), so its cost follows the rows that hold data, not the ring's
  storage. ``chunk == 0``: one pass over every row, unused ones masked (the same score up to float
  summation order; ``model_score_chunk`` in the config).
  """
  width = x.shape[0]
  if chunk == 0 or chunk >= width:
    return model.mse(x, y, jnp.arange(width) < count)
  pad = lambda a: jnp.concatenate([a, jnp.zeros((-width % chunk,) + a.shape[1:], a.dtype)])
  x, y = pad(x), pad(y)

  def one_chunk(i, total):
    xc = jax.lax.dynamic_slice_in_dim(x, i * chunk, chunk)
    yc = jax.lax.dynamic_slice_in_dim(y, i * chunk, chunk)
    mean, _ = model.forward(xc)
    per = jnp.mean((mean - yc) ** 2, axis=-1)                 # (E, chunk)
    w = (i * chunk + jnp.arange(chunk) < count).astype(per.dtype)
    return total + jnp.sum(per * w, axis=-1)

  total = jax.lax.fori_loop(0, (count + chunk - 1) // chunk, one_chunk,
                            jnp.zeros((model.params[0]["w"].shape[0],), jnp.float32))
  return total / jnp.maximum(count, 1).astype(jnp.float32)


# extra_loss(model, x, rows, valid, key) -> scalar: model the ensemble with the parameters being
# trained, x the normalised inputs (E, B, in) of the minibatch, rows (E, B) their row indices into
# the data ring, valid (B,) the real (non-padding) minibatch slots, key a fresh PRNG key per minibatch.
ExtraLoss = Callable[[ModelState, jax.Array, jax.Array, jax.Array, jax.Array], jax.Array]


def make_minibatch_step(config, extra_loss: Optional[ExtraLoss] = None):
  """One minibatch of the fit (docs/algorithm.md §1.3): the gradient of the Gaussian NLL (plus ``extra_loss``)
  over each member's own rows, then one Adam step (:func:`make_optimizer`).

  Returns ``step(model, x, y, valid, rows, key) -> (model, nll, extra)``, ``model`` with its
  ``params`` and ``opt_state`` stepped: ``x`` (E, B, in) normalised inputs, ``y`` (E, B, out)
  targets, ``valid`` (B,) the real slots, ``rows`` (E, B) their indices into the data ring and
  ``key`` are only read by ``extra_loss``; ``extra`` is 0 without it. :func:`fit` and
  ``benchmarks/floor.py`` both time this step.
  """
  opt = make_optimizer(config)

  def nll(params, model, x, y, valid):
    return model.replace(params=params).nll(x, y, valid)

  if extra_loss is None:
    loss_grad = jax.value_and_grad(nll)

    def gradient(model, x, y, valid, rows, key):
      del rows, key
      loss, grads = loss_grad(model.params, model, x, y, valid)
      return loss, jnp.float32(0), grads
  else:
    def nll_plus_extra(params, model, x, y, valid, rows, key):
      trained = model.replace(params=params)
      loss = trained.nll(x, y, valid)
      extra = extra_loss(trained, x, rows, valid, key)
      return loss + extra, (loss, extra)
    total_grad = jax.value_and_grad(nll_plus_extra, has_aux=True)

    def gradient(model, x, y, valid, rows, key):
      (_, (loss, extra)), grads = total_grad(model.params, model, x, y, valid, rows, key)
      return loss, extra, grads

  def step(model, x, y, valid, rows, key):
    loss, extra, grads = gradient(model, x, y, valid, rows, key)
    updates, opt_state = opt.update(grads, model.opt_state, model.params)
    return model.replace(params=optax.apply_updates(model.params, updates), opt_state=opt_state), loss, extra

  return step


def fit(config, model: ModelState, data: replay.Ring, key: jax.Array,
        extra_loss: Optional[ExtraLoss] = None) -> tuple[ModelState, dict[str, jax.Array]]:
  """Trains the ensemble on every row of ``data`` (docs/algorithm.md §1.3). Returns the new state and metrics.

  With ``extra_loss`` the minibatch loss is ``nll + extra_loss(...)``; its key is
  ``fold_in(epoch key, minibatch index)``, so the fit's own key stream is unchanged, and the
  metrics gain ``model_extra_loss`` (the last model epoch's mean extra term; ``model_loss`` stays
  the NLL).
  """
  storage = data.storage
  bsz = config.model_batch_size
  e = config.ensemble_size
  x_all = ensemble.inputs(data.data["obs"], data.data["action"])
  y_all = ensemble.targets(data.data["obs"], data.data["next_obs"], data.data["reward"])
  normalizer = ensemble.fit_normalizer(x_all, replay.valid_mask(data))
  xn = normalizer(x_all)

  n = data.size
  n_train, v_start, v_count = holdout_split(config, n)
  k_order, k_boot, k_epochs = jax.random.split(key, 3)
  order = random_order(k_order, n, storage)
  v_max = validation_width(config, storage)
  v_idx = order[jnp.minimum(v_start + jnp.arange(v_max), storage - 1)]
  x_val, y_val = xn[v_idx], y_all[v_idx]  # gathered once per fit
  # Bootstrap: per member, n_train rows of the training split drawn with replacement.
  boot = order[jax.random.randint(k_boot, (e, storage), 0, jnp.maximum(n_train, 1))]

  step = make_minibatch_step(config, extra_loss)
  num_batches = num_minibatches(config, n_train)

  def score(params):
    return holdout_score(model.replace(params=params), x_val, y_val, v_count, config.model_score_chunk)

  def train_epoch(params, opt_state, key):
    positions = jnp.concatenate([random_order(key, n_train, storage), jnp.zeros((bsz,), jnp.int32)])

    def minibatch(i, carry):
      params, opt_state, total = carry[:3]
      pos = jax.lax.dynamic_slice(positions, (i * bsz,), (bsz,))
      valid = i * bsz + jnp.arange(bsz) < n_train
      rows = boot[:, pos]                                   # (E, B): each member its own rows
      stepped, loss, extra = step(model.replace(params=params, opt_state=opt_state), xn[rows], y_all[rows],
                                  valid, rows, jax.random.fold_in(key, i))
      out = (stepped.params, stepped.opt_state, total + loss)
      return out if extra_loss is None else out + (carry[3] + extra,)

    init = (params, opt_state, jnp.float32(0))
    if extra_loss is not None:
      init += (jnp.float32(0),)
    # ``model_fit_unroll`` minibatches a trip of the loop, then the remainder one a trip: the same
    # steps in the same order, in fewer trips (each trip costs the loop's condition and a launch).
    unroll = config.model_fit_unroll

    def trip(j, carry):
      for u in range(unroll):
        carry = minibatch(j * unroll + u, carry)
      return carry

    out = jax.lax.fori_loop(0, num_batches // unroll, trip, init)
    out = jax.lax.fori_loop(num_batches // unroll * unroll, num_batches, minibatch, out)
    count = jnp.maximum(num_batches, 1)
    return out[0], out[1], tuple(x / count for x in out[2:])

  init_score = score(model.params)
  cap = config.num_epochs_train_model

  def cond(c):
    keep = c["since_update"] < config.patience
    if cap is not None:
      keep &= c["epoch"] < cap
    return keep

  def body(c):
    key, sub = jax.random.split(c["key"])
    params, opt_state, losses = train_epoch(c["params"], c["opt_state"], sub)
    val = score(params)
    improved = jnp.any((c["best"] - val) / jnp.abs(c["best"]) > config.improvement_threshold)
    pick = functools.partial(tree_where, improved)
    return dict(key=key, params=params, opt_state=opt_state, epoch=c["epoch"] + 1,
                best=jnp.where(improved, jnp.minimum(c["best"], val), c["best"]),
                best_params=pick(params, c["best_params"]),
                has_snapshot=c["has_snapshot"] | improved,
                since_update=jnp.where(improved, 0, c["since_update"] + 1),
                loss=losses, val=val)

  c = jax.lax.while_loop(cond, body, dict(
      key=k_epochs, params=model.params, opt_state=model.opt_state, epoch=jnp.int32(0),
      best=init_score, best_params=model.params, has_snapshot=jnp.bool_(False),
      since_update=jnp.int32(0), loss=(jnp.float32(0),) * (1 if extra_loss is None else 2), val=init_score))
  params = tree_where(c["has_snapshot"], c["best_params"], c["params"])
  elites = jnp.argsort(c["best"])[: config.num_elites].astype(jnp.int32)
  metrics = {"model_loss": c["loss"][0], "model_val_score": jnp.mean(c["val"]),
             "model_best_val_score": jnp.mean(c["best"]),
             "model_train_epochs": c["epoch"].astype(jnp.float32)}
  if extra_loss is not None:
    metrics["model_extra_loss"] = c["loss"][1]
  return model.replace(params=params, opt_state=c["opt_state"], normalizer=normalizer, elites=elites), metrics
