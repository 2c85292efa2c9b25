"""scripts/compare_runs.py: the side-by-side table of several runs, checked against numpy, and its
bad-input exits."""
import importlib.util
import json
import os

import numpy as np
import pytest

from lazyrl.run import metrics_log as lzlog

_spec = importlib.util.spec_from_file_location(
    "compare_runs", os.path.join(os.path.dirname(__file__), "..", "scripts", "compare_runs.py"))
compare_runs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(compare_runs)


def _run_dir(path, algo, returns, env="hopper"):
  """A run folder whose eval_return[seed][epoch] is ``returns``; the last seed may lack an epoch."""
  os.makedirs(path)
  with open(path / "config.json", "w") as f:
    json.dump({"config": {"algo": algo, "env": env}, "seeds": list(range(len(returns)))}, f)
  rows = [dict(seed=s, epoch=e, eval_return=float(v), env_steps=1000.0 * (e + 1))
          for s, rs in enumerate(returns) for e, v in enumerate(rs)]
  lzlog.write_csv(str(path / "metrics.csv"), rows)
  return str(path)


def test_table_compares_at_the_last_common_epoch(tmp_path, capsys):
  a = _run_dir(tmp_path / "a", "lamps", [[1, 2, 3, 4], [3, 4, 5, 6], [2, 3, 4]])  # seed 2 lacks epoch 3
  b = _run_dir(tmp_path / "b", "mbpo-sysid", [[0, 5], [2, 1], [1, 3]])
  assert compare_runs.main([a, b, "--out", str(tmp_path / "out")]) == 0
  md = (tmp_path / "out" / "compare.md").read_text()
  row = {l.split("|")[1].strip(): [c.strip() for c in l.split("|")[2:-1]] for l in md.splitlines()
         if l.startswith("| lamps") or l.startswith("| mbpo")}
  # lamps: epoch 3 unfinished by seed 2, so 3 epochs; common epoch = 1 (mbpo-sysid's last)
  assert row["lamps"][:3] == ["3", "3", "3000"]
  v = np.array([2.0, 4.0, 3.0])
  assert row["lamps"][3] == f"{v.mean():.4g} ± {v.std() / np.sqrt(3):.2g}"
  v2 = np.array([3.0, 5.0, 4.0])
  assert row["lamps"][4] == f"{v2.mean():.4g} ± {v2.std() / np.sqrt(3):.2g} (epoch 2)"
  assert row["lamps"][5] == "4 (epoch 2)"
  assert row["mbpo-sysid"][:3] == ["3", "2", "2000"] and row["mbpo-sysid"][5] == "3 (epoch 1)"
  assert "common' is epoch 1" in md
  assert (tmp_path / "out" / "compare.png").stat().st_size > 0


@pytest.mark.parametrize("case, needle", [
    ("missing", "is not a run folder"),
    ("empty", "no config.json"),
    ("envs", "runs of different envs"),
    ("metric", "metric 'success_rate' is not in the metrics.csv"),
])
def test_bad_input(case, needle, tmp_path, capsys):
  a = _run_dir(tmp_path / "a", "lamps", [[1, 2]])
  argv = {"missing": [a, str(tmp_path / "nope")],
          "empty": [a, str(tmp_path)],
          "envs": [a, _run_dir(tmp_path / "b", "lamps", [[1]], env="ant")],
          "metric": [a, "--metric", "success_rate"]}[case]
  assert compare_runs.main(argv + ["--out", str(tmp_path / "out")]) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and needle in err[0]
  assert not (tmp_path / "out").exists()
