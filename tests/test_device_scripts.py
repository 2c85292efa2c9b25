"""scripts/detached.sh: work that outlives one device call is started, collected call after call
(partial results at every collect), and bad input is one line with exit code 2."""
from __future__ import annotations

import os
import subprocess
import tarfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "scripts", "detached.sh")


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
                    (["start", "x"], "start needs a command")):
    r = _run(args, tmp_path)
    assert r.returncode == 2, args
    assert len(r.stderr.strip().splitlines()) == 1 and msg in r.stderr
