"""``lazyrl.run.tensorboard``: per-seed event folders, values read back at their env steps, the config
as text once, and resume without duplicate steps (skipped, or purged as TensorBoard purges)."""
from __future__ import annotations

import json
import os
import textwrap

import numpy as np
import pytest

from lazyrl.errors import LazyRLError
from lazyrl.run import metrics_log
from lazyrl.run import tensorboard as tb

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


def _by_step(points):
  return {s: v for s, v in points}


def _accumulator(logdir):
  """TensorBoard's own reader, when tensorboard is installed (the dev extra has it)."""
  ea_mod = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
  acc = ea_mod.EventAccumulator(logdir, size_guidance={ea_mod.SCALARS: 0, ea_mod.TENSORS: 0})
  acc.Reload()
  return acc


def test_seeds_write_equal_values_at_equal_steps(tmp_path):
  out = str(tmp_path / "run")
  config = {"env": "hopper", "algo": "lamps", "epoch_length": EPOCH_STEPS}
  with tb.TensorBoardLog(out, SEEDS, config=config, kept_rows=[]) as log:
    for e in range(3):
      assert log.write_epoch(_epoch_metrics(e), e) == len(SEEDS)
  assert sorted(os.listdir(os.path.join(out, "tb"))) == ["seed-3", "seed-7"]
  for i, seed in enumerate(SEEDS):
    d = tb.seed_dir(out, seed)
    scalars = tb.read_scalars(d)
    assert set(scalars) == {"eval_return", "model_loss", "epoch"}  # env_steps is the x axis
    for tag in ("eval_return", "model_loss"):
      steps = [s for s, _ in scalars[tag]]
      assert steps == [250, 500, 750]
      want = [float(np.float32(_epoch_metrics(e)[tag][i])) for e in range(3)]
      assert [v for _, v in scalars[tag]] == want
    assert [v for _, v in scalars["epoch"]] == [0.0, 1.0, 2.0]
    (step, text), = tb.read_text(d)["config"]
    assert step == 0 and json.loads(textwrap.dedent(text)) == config
    assert tb.last_step(d) == 750
    acc = _accumulator(d)  # TensorBoard reads the same
    assert sorted(acc.Tags()["scalars"]) == ["epoch", "eval_return", "model_loss"]
    assert [(e.step, e.value) for e in acc.Scalars("eval_return")] == scalars["eval_return"]
    assert "config/text_summary" in acc.Tags()["tensors"]
  # equal steps across seeds: one x axis for every seed
  a, b = (tb.read_scalars(tb.seed_dir(out, s)) for s in SEEDS)
  assert [s for s, _ in a["eval_return"]] == [s for s, _ in b["eval_return"]]


def test_write_rows_skips_what_the_folder_holds(tmp_path):
  out = str(tmp_path / "run")
  with tb.TensorBoardLog(out, SEEDS, config={"a": 1}) as log:
    assert log.write_rows(_rows(range(2))) == 4
  files = {s: tb.event_files(tb.seed_dir(out, s)) for s in SEEDS}
  # a second session, told nothing: every row at or before the last step written is skipped
  with tb.TensorBoardLog(out, SEEDS, config={"a": 1}) as log:
    assert log.write_rows(_rows(range(2))) == 0
    assert log.write_rows(_rows(range(4))) == 4  # epochs 2 and 3 are new
  for s in SEEDS:
    raw = tb.read_scalars(tb.seed_dir(out, s), purge=False)  # every event in the files
    steps = [st for st, _ in raw["eval_return"]]
    assert steps == [250, 500, 750, 1000]
    assert len(tb.read_text(tb.seed_dir(out, s), purge=False)["config"]) == 1  # the config once
    # the second session added one file (it wrote rows); a session writing nothing adds none
    assert len(tb.event_files(tb.seed_dir(out, s))) == len(files[s]) + 1
  with tb.TensorBoardLog(out, SEEDS, config={"a": 1}) as log:
    assert log.write_rows(_rows(range(4))) == 0
  assert all(len(tb.event_files(tb.seed_dir(out, s))) == len(files[s]) + 1 for s in SEEDS)


def test_resume_from_an_earlier_checkpoint_purges_the_later_steps(tmp_path):
  """A run that wrote 4 epochs, crashed, and resumes from the checkpoint of epoch 2: epochs 2 and 3
  are trained again (other values here) and replace the first session's in TensorBoard's view."""
  out = str(tmp_path / "run")
  with tb.TensorBoardLog(out, SEEDS, config={"a": 1}, kept_rows=[]) as log:
    log.write_rows(_rows(range(4)))
  kept = _rows(range(2))  # what the checkpoint holds
  again = [dict(r, eval_return=-r["eval_return"]) for r in _rows(range(2, 5))]
  with tb.TensorBoardLog(out, SEEDS, config={"a": 1}, kept_rows=kept) as log:
    assert log.write_rows(kept) == 0  # already there
    assert log.write_rows(again) == 6
  for i, s in enumerate(SEEDS):
    d = tb.seed_dir(out, s)
    got = tb.read_scalars(d)["eval_return"]
    steps = [st for st, _ in got]
    assert steps == [250, 500, 750, 1000, 1250] and len(set(steps)) == len(steps)
    want_second = [-float(np.float32(_epoch_metrics(e)["eval_return"][i])) for e in (2, 3, 4)]
    assert [v for _, v in got][2:] == want_second
    assert len(tb.read_text(d)["config"]) == 1
    assert [(e.step, e.value) for e in _accumulator(d).Scalars("eval_return")] == got  # TensorBoard agrees
    raw = [st for st, _ in tb.read_scalars(d, purge=False)["eval_return"]]
    assert raw == [250, 500, 750, 1000, 750, 1000, 1250]  # the files keep the old events, purged on read


def test_fresh_run_over_an_old_folder_replaces_it(tmp_path):
  out = str(tmp_path / "run")
  with tb.TensorBoardLog(out, SEEDS, config={"old": True}, kept_rows=[]) as log:
    log.write_rows(_rows(range(3)))
  with tb.TensorBoardLog(out, SEEDS, config={"new": True}, kept_rows=[]) as log:
    log.write_rows(_rows(range(1)))
  d = tb.seed_dir(out, SEEDS[0])
  assert [st for st, _ in tb.read_scalars(d)["eval_return"]] == [250]
  (step, text), = tb.read_text(d)["config"]
  assert json.loads(textwrap.dedent(text)) == {"new": True}


def test_truncated_event_file_is_read_up_to_the_damage(tmp_path):
  d = str(tmp_path / "seed-0")
  with tb.SeedWriter(d) as w:
    for k in range(5):
      w.add_scalars(100 * (k + 1), {"x": float(k)})
  path, = tb.event_files(d)
  data = open(path, "rb").read()
  with open(path, "wb") as f:
    f.write(data[:-7])  # the last record cut short, as by a crash mid-write
  assert [st for st, _ in tb.read_scalars(d)["x"]] == [100, 200, 300, 400]
  with tb.SeedWriter(d) as w:  # resumes after the last readable step
    assert w.last_step == 400 and w.add_scalars(500, {"x": 4.0})
  assert [st for st, _ in tb.read_scalars(d)["x"]] == [100, 200, 300, 400, 500]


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
