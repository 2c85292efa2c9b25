"""``lazyrl.run.tensorboard``: per-seed event folders, values at their env steps as TensorBoard reads
them, the config as text once, and resume by rewriting each folder with the rows the run keeps."""
from __future__ import annotations

import json
import os
import textwrap

import numpy as np
import pytest

from lazyrl.errors import LazyRLError
from lazyrl.run import metrics_log
from lazyrl.run import tensorboard as tb

from tb_events import scalars, texts

SEEDS = (3, 7)
EPOCH_STEPS = 250


def _epoch_metrics(epoch: int) -> dict[str, np.ndarray]:
  """What an epoch returns: (num_seeds,) arrays, env_steps among them."""
  base = np.array(SEEDS, np.float64)
  return {"eval_return": base * 10 + epoch, "model_loss": 1.0 / (epoch + 1) + base / 100,
          "env_steps": np.full(len(SEEDS), (epoch + 1) * EPOCH_STEPS)}


def _rows(epochs):
  rows = []
  for e in epochs:
    rows += metrics_log.rows_from_metrics(_epoch_metrics(e), SEEDS, e)
  return rows


def _steps(logdir, tag="eval_return", purge=True):
  return [s for s, _ in scalars(logdir, purge)[tag]]


def test_seeds_write_equal_values_at_equal_steps(tmp_path):
  out = str(tmp_path / "run")
  config = {"env": "hopper", "algo": "lamps", "epoch_length": EPOCH_STEPS}
  with tb.TensorBoardLog(out, SEEDS, config=config) as log:
    for e in range(3):
      assert log.write_epoch(_epoch_metrics(e), e) == len(SEEDS)
  assert sorted(os.listdir(os.path.join(out, "tb"))) == ["seed-3", "seed-7"]
  for i, seed in enumerate(SEEDS):
    d = tb.seed_dir(out, seed)
    got = scalars(d)
    assert set(got) == {"eval_return", "model_loss", "epoch"}  # env_steps is the x axis
    for tag in ("eval_return", "model_loss"):
      assert [s for s, _ in got[tag]] == [250, 500, 750]
      assert [v for _, v in got[tag]] == [float(np.float32(_epoch_metrics(e)[tag][i])) for e in range(3)]
    assert [v for _, v in got["epoch"]] == [0.0, 1.0, 2.0]
    (step, text), = texts(d)["config"]
    assert step == 0 and json.loads(textwrap.dedent(text)) == config
    assert len(tb.event_files(d)) == 1
  a, b = (scalars(tb.seed_dir(out, s)) for s in SEEDS)  # one x axis for every seed
  assert [s for s, _ in a["eval_return"]] == [s for s, _ in b["eval_return"]]


def test_a_row_not_after_the_last_step_is_not_written(tmp_path):
  """A frozen seed repeats its last good row (same step): TensorBoard shows the seed stop there."""
  out = str(tmp_path / "run")
  rows = _rows(range(2))
  with tb.TensorBoardLog(out, SEEDS) as log:
    assert log.write_rows(rows) == 4
    assert log.write_rows([dict(r, epoch=2) for r in rows[2:]]) == 0  # epoch 1's rows again
    assert log.write_rows(_rows([2])) == 2
  for s in SEEDS:
    assert _steps(tb.seed_dir(out, s), purge=False) == [250, 500, 750]


def test_resume_rewrites_each_folder_with_the_kept_rows(tmp_path):
  """A run that wrote 4 epochs, crashed, and resumes from the checkpoint of epoch 2: the folder is
  written anew with the checkpoint's rows, epochs 2 to 4 follow (other values here), and the files
  hold every step once: there is nothing to purge."""
  out = str(tmp_path / "run")
  with tb.TensorBoardLog(out, SEEDS, config={"a": 1}) as log:
    log.write_rows(_rows(range(4)))
  kept = _rows(range(2))  # what the checkpoint holds
  again = [dict(r, eval_return=-r["eval_return"]) for r in _rows(range(2, 5))]
  with tb.TensorBoardLog(out, SEEDS, config={"a": 1}, kept_rows=kept) as log:
    assert log.write_rows(kept) == 0  # already there
    assert log.write_rows(again) == 6
  for i, s in enumerate(SEEDS):
    d = tb.seed_dir(out, s)
    assert len(tb.event_files(d)) == 1
    got = scalars(d, purge=False)["eval_return"]  # every event of the files
    assert [st for st, _ in got] == [250, 500, 750, 1000, 1250]
    want = [float(np.float32(_epoch_metrics(e)["eval_return"][i])) for e in (0, 1)] + \
        [-float(np.float32(_epoch_metrics(e)["eval_return"][i])) for e in (2, 3, 4)]
    assert [v for _, v in got] == want
    assert scalars(d)["eval_return"] == got  # TensorBoard's view: the same
    assert len(texts(d, purge=False)["config"]) == 1


def test_fresh_run_over_an_old_folder_replaces_it(tmp_path):
  out = str(tmp_path / "run")
  with tb.TensorBoardLog(out, SEEDS, config={"old": True}) as log:
    log.write_rows(_rows(range(3)))
  with tb.TensorBoardLog(out, SEEDS, config={"new": True}) as log:
    log.write_rows(_rows(range(1)))
  d = tb.seed_dir(out, SEEDS[0])
  assert _steps(d, purge=False) == [250]
  (step, text), = texts(d, purge=False)["config"]
  assert json.loads(textwrap.dedent(text)) == {"new": True}


def test_an_event_file_cut_by_a_crash_is_replaced(tmp_path):
  out = str(tmp_path / "run")
  with tb.TensorBoardLog(out, SEEDS) as log:
    log.write_rows(_rows(range(4)))
  d = tb.seed_dir(out, SEEDS[0])
  path, = tb.event_files(d)
  data = open(path, "rb").read()
  with open(path, "wb") as f:
    f.write(data[:-7])  # the last record cut short, as by a kill mid-write
  with tb.TensorBoardLog(out, SEEDS, kept_rows=_rows(range(3))) as log:
    assert log.write_rows(_rows([3])) == 2
  assert path not in tb.event_files(d) and len(tb.event_files(d)) == 1
  assert _steps(d, purge=False) == [250, 500, 750, 1000]


def test_bad_rows_are_one_line_errors(tmp_path):
  log = tb.TensorBoardLog(str(tmp_path), SEEDS)
  with pytest.raises(LazyRLError, match="seed 9, which is not one of this run's seeds"):
    log.write_rows([{"seed": 9, "env_steps": 1, "x": 1.0}])
  with pytest.raises(LazyRLError, match="without 'env_steps'"):
    log.write_rows([{"seed": 3, "x": 1.0}])
  log.close()
  (tmp_path / "file").write_text("")
  with pytest.raises(LazyRLError, match="could not create the TensorBoard folder"):
    tb.SeedWriter(str(tmp_path / "file" / "sub"))
