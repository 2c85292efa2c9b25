"""A run's TensorBoard events as TensorBoard reads them (its ``EventAccumulator``, from the dev
extra's ``tensorboard``): lazyrl writes events and never reads them back."""
from __future__ import annotations

import pytest

ea = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
from tensorboard.util import tensor_util  # noqa: E402


def accumulator(logdir: str, purge: bool = True):
  """TensorBoard's reader of ``logdir``, loaded; ``purge=False`` keeps every event of the files
  (no purge at a restart marker or a step that goes back)."""
  acc = ea.EventAccumulator(logdir, size_guidance={ea.SCALARS: 0, ea.TENSORS: 0}, purge_orphaned_data=purge)
  acc.Reload()
  return acc


def scalars(logdir: str, purge: bool = True) -> dict[str, list[tuple[int, float]]]:
  """``{tag: [(step, value), ...]}`` in the order TensorBoard reads them."""
  acc = accumulator(logdir, purge)
  return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def texts(logdir: str, purge: bool = True) -> dict[str, list[tuple[int, str]]]:
  """``{tag: [(step, text), ...]}`` of the text summaries (tags without ``/text_summary``)."""
  acc = accumulator(logdir, purge)
  out = {}
  for tag in acc.Tags()["tensors"]:
    if tag.endswith("/text_summary"):
      out[tag[:-len("/text_summary")]] = [(e.step, b"".join(tensor_util.make_ndarray(e.tensor_proto).ravel()).decode())
                                          for e in acc.Tensors(tag)]
  return out
