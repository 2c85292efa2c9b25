"""scripts/compare_runs.py: the side-by-side tables of several runs, checked against numpy, folders
split by seed merged into one entry, and its bad-input exits."""
import importlib.util
import json
import os
from typing import NamedTuple

import numpy as np
import pytest

from lazyrl.run import metrics_log as lzlog

_spec = importlib.util.spec_from_file_location(
    "compare_runs", os.path.join(os.path.dirname(__file__), "..", "scripts", "compare_runs.py"))
compare_runs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(compare_runs)


def _run_dir(path, algo, returns, env="hopper", seeds=None, steps=None, config=None, nu_returns=None):
  """A run folder whose eval_return of seed ``seeds[i]`` (default i) at epoch e is ``returns[i][e]``,
  logged at ``steps[i][e]`` env steps (default 1000 (e + 1)); a seed may lack the last epochs.
  ``config`` adds config fields; ``nu_returns`` are the seeds' exploration baselines. The
  exploration checksums and source depend on the seeds, as in the folders of a run split by seed."""
  seeds = list(range(len(returns))) if seeds is None else list(seeds)
  os.makedirs(path)
  meta = {"config": {"algo": algo, "env": env, **(config or {})}, "seeds": seeds,
          "epochs": max(map(len, returns)), "lazyrl_version": "0.1.0",
          "exploration": {"env": env, "count": 1000, "per_seed": True, "source": f"rollouts of seeds {seeds}",
                          "checksum": f"sum-{seeds}", "checksums": [f"sum-{s}" for s in seeds]}}
  if nu_returns is not None:
    meta["exploration"]["mean_episode_return"] = list(nu_returns)
  with open(path / "config.json", "w") as f:
    json.dump(meta, f)
  rows = [dict(seed=seed, epoch=e, eval_return=float(v), wall_s=10.0 + seed + 0.5 * e,
               env_steps=float(steps[i][e]) if steps else 1000.0 * (e + 1))
          for i, (seed, rs) in enumerate(zip(seeds, returns)) for e, v in enumerate(rs)]
  lzlog.write_csv(str(path / "metrics.csv"), rows)
  return str(path)


class Table(NamedTuple):
  head: list
  rows: dict  # run label -> the cells after it


def _tables(md):
  """The markdown tables of ``md``, in order."""
  tables, block = [], []
  for line in md.splitlines() + [""]:
    if line.startswith("|"):
      block.append([c.strip() for c in line.split("|")[1:-1]])
    elif block:
      tables.append(Table(block[0], {cells[0]: cells[1:] for cells in block[2:]}))
      block = []
  return tables


def _cell(values):
  v = np.asarray(values, dtype=np.float64)
  return f"{v.mean():.4g} ± {v.std() / np.sqrt(len(v)):.2g}"


def test_table_compares_at_the_last_common_epoch(tmp_path, capsys):
  a = _run_dir(tmp_path / "a", "lamps", [[1, 2, 3, 4], [3, 4, 5, 6], [2, 3, 4]])  # seed 2 lacks epoch 3
  b = _run_dir(tmp_path / "b", "mbpo-sysid", [[0, 5], [2, 1], [1, 3]])
  assert compare_runs.main([a, b, "--out", str(tmp_path / "out")]) == 0
  md = (tmp_path / "out" / "compare.md").read_text()
  table = _tables(md)[0]
  row = table.rows
  # lamps: epoch 3 unfinished by seed 2, so 3 epochs; common epoch = 1 (mbpo-sysid's last)
  assert row["lamps"][:3] == ["3", "3", "3000"]
  v = np.array([2.0, 4.0, 3.0])
  assert row["lamps"][3] == f"{v.mean():.4g} ± {v.std() / np.sqrt(3):.2g}"
  v2 = np.array([3.0, 5.0, 4.0])
  assert row["lamps"][4] == f"{v2.mean():.4g} ± {v2.std() / np.sqrt(3):.2g} (epoch 2)"
  assert row["lamps"][5] == "4 (epoch 2)"
  assert row["mbpo-sysid"][:3] == ["3", "2", "2000"] and row["mbpo-sysid"][5] == "3 (epoch 1)"
  assert table.head[-1] == "median epoch wall time (s)"
  assert row["lamps"][6] == f"{np.median([10.0 + s + 0.5 * e for s in range(3) for e in range(3)]):.3g}"
  assert row["mbpo-sysid"][6] == f"{np.median([10.0 + s + 0.5 * e for s in range(3) for e in range(2)]):.3g}"
  assert "common' is epoch 1" in md
  assert (tmp_path / "out" / "compare.png").stat().st_size > 0


def test_folders_split_by_seed_merge_into_one_entry(tmp_path):
  returns = [[1, 2, 3, 4], [3, 4, 5, 6], [2, 3, 4, 5], [0, 1, 2]]  # seed 3 lacks epoch 3
  whole = _run_dir(tmp_path / "whole" / "hopper-lamps", "lamps", returns)
  other = _run_dir(tmp_path / "whole" / "hopper-mbpo-sysid", "mbpo-sysid", [[0, 5, 1, 2], [2, 1, 1, 0]])
  part1 = _run_dir(tmp_path / "p1" / "hopper-lamps", "lamps", returns[:2])  # train.py --seed 0 --seeds 2
  part2 = _run_dir(tmp_path / "p2" / "hopper-lamps", "lamps", returns[2:], seeds=[2, 3])  # --seed 2 --seeds 2
  assert compare_runs.main([whole, other, "--out", str(tmp_path / "out-whole")]) == 0
  assert compare_runs.main([part1, other, part2, "--out", str(tmp_path / "out-split")]) == 0
  md_whole = (tmp_path / "out-whole" / "compare.md").read_text()
  md_split = (tmp_path / "out-split" / "compare.md").read_text()
  note = f"\nMerged into lamps: {part1} (seeds 0, 1), {part2} (seeds 2, 3).\n"
  assert note in md_split and "Merged" not in md_whole
  assert md_split.replace(note, "") == md_whole
  lamps = _tables(md_split)[0].rows["lamps"]
  assert lamps[:3] == ["4", "3", "3000"]  # 4 seeds; epoch 3 is not finished by seed 3 of part2


def test_the_exploration_baseline_of_merged_folders(tmp_path, monkeypatch):
  returns = [[1, 2], [3, 4], [2, 3], [0, 1]]
  nu = [3200.0, 3310.5, 3150.25, 3290.0]
  part1 = _run_dir(tmp_path / "p1" / "hopper-lamps", "lamps", returns[:2], nu_returns=nu[:2])
  part2 = _run_dir(tmp_path / "p2" / "hopper-lamps", "lamps", returns[2:], seeds=[2, 3], nu_returns=nu[2:])
  mbpo = _run_dir(tmp_path / "hopper-mbpo", "mbpo", [[0, 1], [1, 2]])  # no ν: no baseline
  assert compare_runs.main([part1, part2, mbpo, "--out", str(tmp_path / "out")]) == 0
  assert (tmp_path / "out" / "compare.png").stat().st_size > 0  # drawn with its dashed line
  md = (tmp_path / "out" / "compare.md").read_text()
  drawn = {}
  monkeypatch.setattr("lazyrl.run.plotting.plot_runs",
                      lambda path, runs, metrics, title, baselines=None: drawn.update(baselines or {}))
  assert compare_runs.main([part1, part2, mbpo, "--out", str(tmp_path / "out")]) == 0
  (line,) = [x for x in md.splitlines() if x.startswith("Exploration baseline")]
  assert line.endswith(f"seeds: lamps {_cell(nu)} (4 seeds).") and "mbpo" not in line
  assert drawn == {"lamps": pytest.approx(np.mean(nu))}
  half = _run_dir(tmp_path / "p3" / "hopper-lamps", "lamps", [[5, 6]], seeds=[4], nu_returns=[None])
  assert compare_runs.main([part1, half, "--out", str(tmp_path / "out2")]) == 0  # one seed without: none
  assert "Exploration baseline" not in (tmp_path / "out2" / "compare.md").read_text()


def test_a_seed_in_two_merged_folders_is_an_error(tmp_path, capsys):
  a = _run_dir(tmp_path / "a", "lamps", [[1, 2], [3, 4]])
  b = _run_dir(tmp_path / "b", "lamps", [[1, 2], [3, 4]], seeds=[1, 2])
  assert compare_runs.main([a, b, "--out", str(tmp_path / "out")]) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert err == [f"compare_runs.py: error: seed 1 of lamps is in both {a} and {b}"]
  assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("names", [("hopper-lamps", "hopper-lamps-wide"), ("hopper-lamps", "hopper-lamps")])
def test_different_configs_stay_apart(names, tmp_path):
  a = _run_dir(tmp_path / "x" / names[0], "lamps", [[1, 2], [3, 4]])
  b = _run_dir(tmp_path / "y" / names[1], "lamps", [[5, 6]], seeds=[2], config={"sac_hidden_size": 256})
  assert compare_runs.main([a, b, "--out", str(tmp_path / "out")]) == 0
  md = (tmp_path / "out" / "compare.md").read_text()
  # told apart by their folder names, or by their paths where the names are equal
  tags = names if names[0] != names[1] else (os.path.normpath(a), os.path.normpath(b))
  rows = _tables(md)[0].rows
  assert list(rows) == [f"lamps [{tags[0]}]", f"lamps [{tags[1]}]"]
  assert [rows[label][0] for label in rows] == ["2", "1"]
  assert "Merged" not in md


def test_value_at_steps_and_area_under_the_curve_against_numpy(tmp_path):
  # uneven logged steps, different per seed; mbpo-sysid ends first, so E = 4000
  lamps_steps = [[700, 1500, 2600, 3100, 4700], [900, 1400, 2900, 3500, 5000]]
  lamps_returns = [[1, 4, 2, 8, 5], [0, 3, 6, 7, 9]]
  mbpo_steps = [[1000, 2000, 4000], [1000, 2500, 4000]]
  mbpo_returns = [[2, 2, 3], [1, 5, 4]]
  a = _run_dir(tmp_path / "a", "lamps", lamps_returns, steps=lamps_steps)
  b = _run_dir(tmp_path / "b", "mbpo-sysid", mbpo_returns, steps=mbpo_steps)
  at = [800, 1500, 3000, 4500]
  assert compare_runs.main([a, b, "--at-steps", *map(str, at), "--out", str(tmp_path / "out")]) == 0
  md = (tmp_path / "out" / "compare.md").read_text()
  table = _tables(md)[1]
  end, aucs = 4000.0, {}
  assert table.head == ["run"] + [f"eval_return @ {s} steps" for s in at] + ["AUC: mean eval_return up to 4000 steps"]
  for label, steps, returns in (("lamps", lamps_steps, lamps_returns), ("mbpo-sysid", mbpo_steps, mbpo_returns)):
    x, y = np.asarray(steps, dtype=np.float64), np.asarray(returns, dtype=np.float64)
    expect = []
    for s in at:  # the last epoch logged at <= s, where every seed has one and the run got to s
      reached = x[:, -1].max() >= s and (x[:, 0] <= s).all()
      expect.append(_cell([yi[xi <= s][-1] for xi, yi in zip(x, y)]) if reached else "—")
    means = []
    for xi, yi in zip(x, y):  # trapezoids from the seed's first epoch to E, divided by the span
      grid = np.append(xi[xi < end], end)
      vals = np.interp(grid, xi, yi)
      means.append(np.sum(np.diff(grid) * (vals[1:] + vals[:-1]) / 2) / (end - xi[0]))
    expect.append(_cell(means))
    assert table.rows[label] == expect
    aucs[label] = np.asarray(means)
  # the pairs' AUC differences: mean difference, sqrt(se_a² + se_b²), and their ratio
  diff = _tables(md)[2]
  se = {k: v.std() / np.sqrt(len(v)) for k, v in aucs.items()}
  d, sd = aucs["lamps"].mean() - aucs["mbpo-sysid"].mean(), np.sqrt(se["lamps"] ** 2 + se["mbpo-sysid"] ** 2)
  assert diff.head[0] == "pair" and diff.rows["lamps − mbpo-sysid"] == [f"{d:.4g}", f"{sd:.2g}", f"{d / sd:.1f}"]
  # seed 1 of lamps has no epoch by 800 steps; mbpo-sysid has none by 800 and stopped at 4000
  assert table.rows["lamps"][0] == table.rows["mbpo-sysid"][0] == table.rows["mbpo-sysid"][3] == "—"
  assert table.rows["lamps"][3] == _cell([8.0, 7.0])
  assert table.rows["mbpo-sysid"][4] == _cell([7000 / 3000, 11250 / 3000]) == "3.042 ± 0.5"
  assert "E = 4000" in md
  # default counts: 4, ending at E, spaced by E / 4 rounded to the fewest steps of an epoch (700)
  assert compare_runs.main([a, b, "--out", str(tmp_path / "out2")]) == 0
  head = _tables((tmp_path / "out2" / "compare.md").read_text())[1].head
  assert head[1:-1] == [f"eval_return @ {s} steps" for s in (700, 1400, 2100, 4000)]


@pytest.mark.parametrize("at_steps, needle", [
    (["0"], "--at-steps must be >= 1"),
    (["x"], "--at-steps must be an integer"),
    (["2000", "1000"], "--at-steps must be increasing"),
    (["1000", "1000"], "--at-steps must be increasing"),
])
def test_bad_at_steps(at_steps, needle, tmp_path, capsys):
  a = _run_dir(tmp_path / "a", "lamps", [[1, 2]])
  with pytest.raises(SystemExit) as e:
    compare_runs.main([a, "--at-steps", *at_steps, "--out", str(tmp_path / "out")])
  assert e.value.code == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and err[0].startswith("compare_runs.py: error: ") and needle in err[0]
  assert not (tmp_path / "out").exists()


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
