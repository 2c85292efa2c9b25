"""tools/*.sh, the tools for long jobs on a remote GPU host, and benchmarks/gpu_*.sh: tools/detached.sh
starts a job that outlives its caller and collects it again and again (partial results at every
collect); bad input is one line with exit code 2; every tool begins with its usage and names no
particular machine."""
from __future__ import annotations

import glob
import os
import re
import subprocess
import tarfile
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "tools", "detached.sh")
TOOLS = sorted(glob.glob(os.path.join(ROOT, "tools", "*.sh")))
GPU_BENCHMARKS = sorted(glob.glob(os.path.join(ROOT, "benchmarks", "gpu_*.sh")))
MOVED = ("detached", "device_site", "interleaved_call", "pointmaze_runs", "train_experts_gpu")


def _run(args, tmp_path, **env):
  e = dict(os.environ, WORK=str(tmp_path / "work"), OUT=str(tmp_path / "out"), **env)
  return subprocess.run(["bash", SCRIPT, *args], env=e, capture_output=True, text=True, timeout=60)


def _members(tmp_path, name):
  with tarfile.open(tmp_path / "out" / f"{name}.tar") as t:
    return {m.name: (t.extractfile(m).read().decode() if m.isfile() else None) for m in t.getmembers()}


def test_detached_start_then_collect_partial_then_finished(tmp_path):
  work = (tmp_path / "work").as_posix()
  flag = tmp_path / "go"
  # the job writes a first result at once, waits for a flag file, writes a second one and fails (rc 3)
  cmd = (f'mkdir -p "$OUT/bench"; echo one > "$OUT/bench/a.json"; echo started; '
         f'while [ ! -f {flag} ]; do sleep 0.2; done; echo two > "$OUT/bench/b.json"; exit 3')
  r = _run(["start", "job", "bash", "-c", cmd], tmp_path)
  assert r.returncode == 0 and "started job" in r.stdout
  assert os.path.isfile(os.path.join(work, "job.pid"))
  deadline = time.time() + 20
  while not os.path.exists(os.path.join(work, "job", "bench", "a.json")) and time.time() < deadline:
    time.sleep(0.1)
  r = _run(["collect", "job"], tmp_path, WAIT_S="1")
  assert r.returncode == 0 and "running" in r.stdout
  m = _members(tmp_path, "job")
  assert m["job/bench/a.json"] == "one\n" and "job/bench/b.json" not in m and "job/rc" not in m
  flag.write_text("")
  r = _run(["collect", "job"], tmp_path, WAIT_S="20")
  assert r.returncode == 0 and "finished (rc 3)" in r.stdout and "started" in r.stdout  # the log's tail
  m = _members(tmp_path, "job")
  assert m["job/bench/b.json"] == "two\n" and m["job/rc"].strip() == "3"
  assert "started" in m["job/detached.log"]


def test_detached_bad_input(tmp_path):
  for args, msg in ((["bogus", "x"], "unknown verb 'bogus' (valid: start, collect)"),
                    (["collect", "never"], "nothing started as never"),
                    (["start", "x"], "start needs a command"),
                    ([], "usage: detached.sh start NAME COMMAND... | collect NAME"),
                    (["start"], "usage: detached.sh")):
    r = _run(args, tmp_path)
    assert r.returncode == 2, args
    assert len(r.stderr.strip().splitlines()) == 1 and msg in r.stderr


def test_gpu_bench_call_runs_iteration_time_or_floor_per_env(tmp_path):
  """benchmarks/gpu_bench_call.sh: one process per BENCH entry with its seeds and flags, the
  iteration benchmark by default and floor.py with BENCH_SCRIPT=floor (python3 stubbed out)."""
  stub = tmp_path / "bin"
  stub.mkdir()
  (stub / "python3").write_text('#!/bin/sh\necho "ARGS $*"\n')
  (stub / "python3").chmod(0o755)
  script = os.path.join(ROOT, "benchmarks", "gpu_bench_call.sh")
  env = dict(os.environ, PATH=f"{stub}:{os.environ['PATH']}", OUT=str(tmp_path / "out"), LAZYRL_COMMIT="abc")
  for extra, want in (({}, ["benchmarks/iteration_time.py --algo lamps --epochs 1 --warmup 1 --env ant --seeds 1 5",
                            "benchmarks/iteration_time.py --algo lamps --epochs 1 --warmup 1 --env hopper --seeds 2"]),
                      ({"BENCH_SCRIPT": "floor", "TAG": "parts", "BENCH_SET": "--units sac_update"},
                       ["benchmarks/floor.py --env ant --seeds 1 5 --exploration random --out "
                        f"{tmp_path / 'out' / 'bench'} --units sac_update --tag parts"])):
    log = tmp_path / "out" / "bench" / "log.txt"
    if log.exists():
      log.unlink()
    r = subprocess.run(["bash", script], env=dict(env, BENCH="ant:1,5 hopper:2" if not extra else "ant:1,5", **extra),
                       cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert r.returncode in (0, 1), r.stderr  # the final grep finds no JSON line: rc 1
    args = [line[5:] for line in log.read_text().splitlines() if line.startswith("ARGS ")]
    assert len(args) == len(want)
    for got, w in zip(args, want):
      assert got.startswith(w), (got, w)


def test_train_experts_gpu_sequential_trains_one_env_at_a_time(tmp_path):
  """tools/train_experts_gpu.sh with LAZYRL_EXPERT_SEQUENTIAL=1: the trainings run one after
  another (each ends before the next starts), with the scaled budgets and 75% of the GPU memory
  each; the default runs them at once at 17% (python3 stubbed: arithmetic passes through)."""
  import sys
  stub = tmp_path / "bin"
  stub.mkdir()
  events = tmp_path / "events.txt"
  (stub / "python3").write_text(
      '#!/bin/sh\nif [ "$1" = "-c" ]; then exec "%s" "$@"; fi\n[ "$1" = "-m" ] && exit 0\n'
      'echo "start $3 $8 $XLA_PYTHON_CLIENT_MEM_FRACTION" >> "%s"\nsleep 0.5\necho "end $3" >> "%s"\n'
      % (sys.executable, events, events))
  (stub / "python3").chmod(0o755)
  script = os.path.join(ROOT, "tools", "train_experts_gpu.sh")
  env = dict(os.environ, PATH=f"{stub}:{os.environ['PATH']}", LAZYRL_EXPERT_WORK=str(tmp_path / "w"),
             LAZYRL_EXPERT_ENVS="hopper walker2d")
  env.pop("XLA_PYTHON_CLIENT_MEM_FRACTION", None)
  for seq, want in (("1", ["start hopper 3.0 0.75", "end hopper", "start walker2d 3.2 0.75", "end walker2d"]),
                    ("0", None)):
    events.unlink(missing_ok=True)
    r = subprocess.run(["bash", script, str(tmp_path / f"out{seq}"), "0.5"], env=dict(env, LAZYRL_EXPERT_SEQUENTIAL=seq),
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    lines = events.read_text().splitlines()
    if want:
      assert lines == want
      assert "hopper: 3.0 minutes alone" in (tmp_path / f"out{seq}" / "log.txt").read_text()
    else:  # at once: both start before either ends
      assert [l.split()[0] for l in lines] == ["start", "start", "end", "end"], lines
      assert all(l.endswith("0.17") for l in lines if l.startswith("start"))
    assert (tmp_path / f"out{seq}" / "experts.tar").exists()


def test_the_tools_are_in_tools_and_scripts_holds_what_a_user_runs():
  assert sorted(os.path.basename(p) for p in glob.glob(os.path.join(ROOT, "scripts", "*"))) == [
      "compare_runs.py", "exact_domains.py", "make_exploration.py", "train.py"]
  assert {os.path.basename(p)[:-3] for p in TOOLS} == set(MOVED) | {"small_tasks"}
  assert os.path.isfile(os.path.join(ROOT, "tools", "README.md"))
  readme = open(os.path.join(ROOT, "tools", "README.md")).read()
  for name in MOVED + ("parallel_runs", "small_tasks"):
    assert f"`{name}." in readme, name


@pytest.mark.parametrize("path", TOOLS + GPU_BENCHMARKS, ids=os.path.basename)
def test_every_tool_begins_with_its_usage_and_names_no_particular_machine(path):
  text = open(path).read()
  head = text.splitlines()[:3]
  assert any(line.startswith("# usage") for line in head), head
  for pattern in (r"/work/", r"#\d", r"issue", r"device call", r"lent\b", r"this\ssession",
                  r"scripts/(detached|device_site|interleaved_call|pointmaze_runs|train_experts_gpu)"):
    assert not re.search(pattern, text, re.I), (pattern, path)


@pytest.mark.parametrize("path", GPU_BENCHMARKS, ids=os.path.basename)
def test_gpu_benchmarks_source_tools_device_site(path):
  assert re.search(r"^\. .*tools/device_site\.sh", open(path).read(), re.M)


@pytest.mark.parametrize("script,env,msg", [
    ("train_experts_gpu.sh", {}, "train_experts_gpu.sh: error: usage: train_experts_gpu.sh OUTDIR [SCALE]"),
    ("interleaved_call.sh", {}, "interleaved_call.sh: error: set NAME"),
    ("interleaved_call.sh", {"NAME": "x"}, "interleaved_call.sh: error: set ENVS"),
])
def test_tools_bad_input_is_one_line_and_exit_2(script, env, msg, tmp_path):
  e = {k: v for k, v in os.environ.items() if k not in ("NAME", "ENVS")}
  r = subprocess.run(["bash", os.path.join(ROOT, "tools", script)], env=dict(e, WORK=str(tmp_path), **env),
                     cwd=tmp_path, capture_output=True, text=True, timeout=60)
  assert r.returncode == 2 and r.stderr.strip().splitlines() == [r.stderr.strip()] and msg in r.stderr, r.stderr


@pytest.mark.parametrize("args,msg", [
    ([], "usage: small_tasks.sh run TASK [FIRST_SEED [SEEDS [ALGO]]] | compare TASK"),
    (["run", "hopper"], "unknown task 'hopper' (valid: inverted_double_pendulum, reacher, pusher)"),
    (["go", "reacher"], "unknown verb 'go' (valid: run, compare)"),
    (["run", "reacher", "0", "0"], "FIRST_SEED must be >= 0 and SEEDS >= 1, got '0' '0'"),
    (["run", "reacher", "0", "5", "sac"], "unknown algorithm 'sac' (valid: lamps, mbpo-sysid, mbpo-sysid-2x, mbpo)"),
    (["compare", "pusher"], "no runs of pusher under"),
])
def test_small_tasks_bad_input_is_one_line_and_exit_2(args, msg, tmp_path):
  r = subprocess.run(["bash", os.path.join(ROOT, "tools", "small_tasks.sh"), *args],
                     env=dict(os.environ, RUNS=str(tmp_path / "runs")), cwd=ROOT, capture_output=True,
                     text=True, timeout=60)
  assert r.returncode == 2 and r.stderr.strip().splitlines() == [r.stderr.strip()] and msg in r.stderr, r.stderr
