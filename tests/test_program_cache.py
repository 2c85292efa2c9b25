"""The programs kept across processes (lazyrl.run.program_cache): the same numbers as the traced
programs, no tracing when the file is there, one file per config, a damaged file replaced, and
file names that do not change from one process to the next."""
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from lazyrl.datasets.format import from_arrays
from lazyrl.run import program_cache, programs

from engine_helpers import random_arrays, tiny_config

HERE = os.path.dirname(os.path.abspath(__file__))
SEEDS = [0, 1]


def raw(tree):
  return [np.asarray(jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x)
          for x in jax.tree.leaves(tree)]


@pytest.fixture
def cache(tmp_path):
  program_cache.set_directory(tmp_path / "programs")
  program_cache._LOADED.clear()
  yield tmp_path / "programs"
  program_cache.set_directory(None)
  program_cache._LOADED.clear()


def exploration(env):
  return from_arrays(random_arrays(env), {"env": env, "source": "test"})


def one_epoch(cfg, ex):
  """(init, state after one epoch, metrics), raw arrays: through the cache when it is set."""
  states = programs.init_seeds(cfg, programs.seed_keys(SEEDS), ex)
  first = raw(states)
  after, metrics = programs.compile_epoch(cfg, states)(states)
  return first, raw(after), raw(metrics)


def counting_exports(monkeypatch):
  calls = []
  real = program_cache.export.export

  def export(fn, *a, **k):
    calls.append(fn)
    return real(fn, *a, **k)
  monkeypatch.setattr(program_cache.export, "export", export)
  return calls


def test_the_cached_programs_give_the_traced_programs_numbers_and_a_second_process_traces_nothing(
    cache, monkeypatch):
  cfg = tiny_config("pointmaze", "lamps")
  ex = exploration("pointmaze")
  program_cache.set_directory(None)
  want = one_epoch(cfg, ex)
  want_shapes = jax.eval_shape(programs.make_init(cfg), programs.seed_keys(SEEDS), ex)
  program_cache.set_directory(cache)
  exports = counting_exports(monkeypatch)
  for attempt in range(2):  # the first exports and writes; the second, as a new process would, reads
    program_cache._LOADED.clear()
    shapes = programs.state_shapes(cfg, SEEDS, ex)
    assert jax.tree.structure(shapes) == jax.tree.structure(want_shapes)
    assert [(x.shape, x.dtype) for x in jax.tree.leaves(shapes)] == \
        [(x.shape, x.dtype) for x in jax.tree.leaves(want_shapes)]
    got = one_epoch(cfg, ex)
    for a, b in zip(want, got):
      assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert len(exports) == 2  # the init and the epoch, both in the first attempt only
    assert sorted(p.name.split("-")[0] for p in cache.iterdir()) == ["epoch", "init"]


def test_each_config_has_its_own_file_and_a_damaged_file_is_replaced(cache, monkeypatch):
  ex = exploration("pointmaze")
  keys = programs.seed_keys(SEEDS)
  a, b = tiny_config("pointmaze", "lamps"), tiny_config("pointmaze", "lamps", sac_lr=1e-3)
  assert program_cache.entry_name("init", a, (keys, ex)) != program_cache.entry_name("init", b, (keys, ex))
  assert program_cache.entry_name("init", a, (keys, ex)) != program_cache.entry_name("epoch", a, (keys, ex))
  programs.state_shapes(a, SEEDS, ex)
  path, = cache.iterdir()
  path.write_bytes(b"not a program")
  program_cache._LOADED.clear()
  exports = counting_exports(monkeypatch)
  programs.state_shapes(a, SEEDS, ex)
  assert len(exports) == 1 and path.stat().st_size > 1000
  assert not [p for p in cache.iterdir() if p.name.endswith(".tmp")]


NAME = """
import sys
sys.path.insert(0, {here!r})
from engine_helpers import random_arrays, tiny_config
from lazyrl.datasets.format import from_arrays
from lazyrl.run import program_cache, programs
import jax
cfg = tiny_config("hopper", "lamps")
ex = from_arrays(random_arrays("hopper"), {{"env": "hopper", "source": "test"}})
like = jax.eval_shape(programs.make_init(cfg), programs.seed_keys([0, 1]), ex)
print(program_cache.entry_name("epoch", cfg, (like,)))
"""


def test_a_programs_file_name_is_the_same_in_every_process():
  """MJX's model holds numpy arrays as static fields, printed with their addresses: the name leaves
  them out, so a second process finds the first one's file."""
  names = [subprocess.run([sys.executable, "-c", NAME.format(here=HERE)], capture_output=True, text=True,
                          timeout=300, check=True).stdout.strip() for _ in range(2)]
  assert names[0] == names[1] and names[0].startswith("epoch-hopper-lamps-")


def test_a_folder_that_cannot_be_written_costs_only_the_next_tracing(tmp_path, capsys):
  (tmp_path / "a-file").write_text("x")
  program_cache.set_directory(tmp_path / "a-file" / "programs")
  program_cache._LOADED.clear()
  try:
    cfg = tiny_config("pointmaze", "lamps")
    ex = exploration("pointmaze")
    shapes = programs.state_shapes(cfg, SEEDS, ex)
    want = jax.eval_shape(programs.make_init(cfg), programs.seed_keys(SEEDS), ex)
    assert jax.tree.structure(shapes) == jax.tree.structure(want)
  finally:
    program_cache.set_directory(None)
    program_cache._LOADED.clear()
  err = capsys.readouterr().err
  assert "lazyrl: the traced program was not kept in" in err and "the next process traces it again" in err
