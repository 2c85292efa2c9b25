"""Seeds over several devices: 4 host CPU devices in a subprocess, and the CLI's checks.

A sharded run is another XLA compilation, which rounds some float sums differently (1e-7 relative
in the first epoch). On pointmaze's short (15-step) episodes of this test's config that is all it
does: counts, keys and eval returns agree exactly, losses to ~1e-6 after two epochs, hence the
tolerance. This is not a claim for contact-rich envs: there the last bit grows to O(1) within an
episode and a sharded run agrees with a one-device run only in distribution (docs/reliability.md).
The same program on the same device count is bitwise reproducible, which the checkpoint checks use.
"""
import importlib.util
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from lazyrl.run import sharding
from lazyrl.errors import LazyRLError

from engine_helpers import run_main

HERE = os.path.dirname(os.path.abspath(__file__))
_spec = importlib.util.spec_from_file_location("train_script", os.path.join(HERE, "..", "scripts", "train.py"))
train_script = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(train_script)

EXACT = ("seed", "epoch", "env_steps", "sac_updates", "sac_buffer_size", "rollout_length",
         "model_train_epochs", "eval_return", "success_rate", "nonfinite")


@pytest.fixture(scope="module")
def job(tmp_path_factory):
  work = tmp_path_factory.mktemp("sharding")
  env = dict(os.environ, JAX_PLATFORMS="cpu", MUJOCO_GL="disable",
             XLA_FLAGS=os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4")
  proc = subprocess.run([sys.executable, os.path.join(HERE, "sharding_job.py"), str(work)], env=env,
                        capture_output=True, text=True, timeout=900, check=False)
  lines = [l for l in proc.stdout.splitlines() if l.startswith("RESULT ")]
  assert proc.returncode == 0 and lines, proc.stderr[-3000:]
  return json.loads(lines[-1][len("RESULT "):])


def assert_same_run(rows, ref, what):
  assert len(rows) == len(ref) == 8, what  # 4 seeds x 2 epochs
  for r, q in zip(rows, ref):
    for k in q:
      if k == "wall_s":
        continue
      if k in EXACT:
        assert r[k] == q[k], f"{what}: {k} seed {q['seed']} epoch {q['epoch']}"
      else:
        np.testing.assert_allclose(r[k], q[k], rtol=2e-5, atol=1e-6,
                                   err_msg=f"{what}: {k} seed {q['seed']} epoch {q['epoch']}")


def test_four_devices_give_the_one_device_metrics(job):
  assert job["devices"] == 4 and job["code_one"] == job["code_four"] == 0
  assert_same_run(job["rows_four"], job["rows_one"], "4 devices vs 1")
  losses = [r["critic_loss"] for r in job["rows_four"] if r["epoch"] == 0]
  assert len(set(losses)) == 4  # still one row per seed, and the seeds differ


def test_state_is_sharded_with_no_communication(job):
  assert job["leaf_devices"] == [4] and job["leaf_shard_rows"] == [1]  # one seed per device
  assert job["metrics_shapes"] == [[4]]
  assert job["collectives"] == []  # the compiled epoch exchanges nothing between devices
  # 4 runs (one resumed on 1 device), 6 epochs: one compiled epoch and init per device count
  assert job["compiles"] == {"init": 2, job["epoch_name"]: 1, "_epoch_shards": 1}
  assert job["new_traces"] == 0  # the in-process epoch on 4 devices reuses the CLI runs' trace


def test_checkpoint_moves_across_device_counts(job):
  # written on 4 devices after epoch 1, resumed on 1 device: same metrics as the uninterrupted runs
  assert job["code_cut"] == 0 and job["code_resume"] == 0
  cut = job["rows_cut"]
  first = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows if r["epoch"] == 0]
  assert first(cut) == first(job["rows_four"])  # the same program on the same devices: bitwise
  assert_same_run(cut, job["rows_one"], "4 devices, resumed on 1")
  assert_same_run(cut, job["rows_four"], "4 devices, resumed on 1 vs 4 devices")
  # the 4-device checkpoint restores onto a 2-device mesh and onto one device, bitwise alike
  assert job["restored_devices"] == [2, 1] and job["restored_equal"]


def test_an_env_first_built_inside_shard_map_does_not_break_later_traces(job):
  """mbrl.components builds a config's env on no mesh even when its first call is inside the
  epoch's shard_map: the init traced after it on the mesh runs and gives the same states."""
  assert job["env_first_built_in_shard_map"] is True


def test_device_errors_in_the_subprocess(job):
  code, err = job["err_multiple"]
  assert code == 2 and len(err) == 1 and "4 seeds is not a multiple of 3 devices" in err[0]
  code, err = job["err_default"]
  assert code == 2 and len(err) == 1 and "6 seeds is not a multiple of 4 devices (all local devices)" in err[0]


@pytest.mark.parametrize("argv,needle", [
    (["--env", "pointmaze", "--devices", "0"], "--devices must be >= 1, got 0"),
    (["--env", "pointmaze", "--seeds", "4", "--devices", "2"], "--devices 2 asks for more devices than the 1 available"),
])
def test_bad_devices_flag(argv, needle, capsys):
  code, err = run_main(train_script.main, argv, capsys)
  assert code == 2 and len(err) == 1 and needle in err[0], err


def test_one_device_is_the_unsharded_path():
  assert sharding.device_count(None, 3) == 1 and sharding.seed_mesh(1, 3) is None
  tree = {"a": np.zeros((3, 2))}
  assert sharding.shard_seeds(tree, None) is tree
  with pytest.raises(LazyRLError, match="more devices than the 1 available"):
    sharding.seed_mesh(4, 4)
