"""The import graph: no circle in ``src/``, ``scripts/``, ``benchmarks/`` or ``tools/``, and every
layer of the package imports only the layers below it.

Layers of ``lazyrl``, bottom to top (a module may import its own folder and any lower layer):

    errors, version, util  ->  envs  ->  config  ->  datasets  ->  engine  ->  run  ->  lazyrl/__init__  ->  cli

``lazyrl.exact`` (the Figure-2 domains) stands beside them and imports only ``errors``, ``version``,
``util`` and itself; of the others only ``cli`` (the command-line programs) imports it. Every import
counts, also one inside a function.
"""
from __future__ import annotations

import ast
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SRC = os.path.join(ROOT, "src")
LAYERS = {"errors": 0, "version": 0, "util": 0, "envs": 1, "config": 2, "datasets": 3, "engine": 4,
          "run": 5, "": 6, "cli": 7}
EXACT_MAY_IMPORT = {"errors", "version", "util", "exact"}


def _package_modules() -> dict[str, str]:
  mods = {}
  for d, _, files in os.walk(os.path.join(SRC, "lazyrl")):
    for f in files:
      if f.endswith(".py"):
        rel = os.path.relpath(os.path.join(d, f), SRC)[:-3].replace(os.sep, ".")
        mods[rel[: -len(".__init__")] if rel.endswith(".__init__") else rel] = os.path.join(d, f)
  return mods


def _imports(path: str, known: set[str], local: set[str]) -> set[str]:
  """The known modules that the file at ``path`` imports (``from a import b`` counts ``a.b`` when
  that is a module, else ``a``); names in ``local`` are sibling files of a script folder."""
  out = set()
  for node in ast.walk(ast.parse(open(path).read(), path)):
    if isinstance(node, ast.Import):
      names = [a.name for a in node.names]
    elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
      names = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in known else node.module
               for a in node.names]
    else:
      continue
    for n in names:
      if n in known or n in local:
        out.add(n)
      elif n.split(".")[0] == "lazyrl":  # a name inside a module: the longest known prefix
        parts = n.split(".")
        while parts and ".".join(parts) not in known:
          parts.pop()
        if parts:
          out.add(".".join(parts))
  return out


def _layer(module: str) -> str:
  parts = module.split(".")
  return parts[1] if len(parts) > 1 else ""


def _graph() -> dict[str, set[str]]:
  mods = _package_modules()
  known = set(mods)
  graph = {m: _imports(p, known, set()) - {m} for m, p in mods.items()}
  for folder in ("scripts", "benchmarks", "tools"):
    d = os.path.join(ROOT, folder)
    files = [f[:-3] for f in os.listdir(d) if f.endswith(".py")] if os.path.isdir(d) else []
    for f in files:
      graph[f"{folder}/{f}"] = {n if n in known else f"{folder}/{n}"
                                for n in _imports(os.path.join(d, f + ".py"), known, set(files)) if n != f}
  return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
  state, stack = {}, []

  def visit(n):
    state[n] = 1
    stack.append(n)
    for m in sorted(graph.get(n, ())):
      if state.get(m) == 1:
        return stack[stack.index(m):] + [m]
      if m not in state and (c := visit(m)):
        return c
    state[n] = 2
    stack.pop()
    return None

  for n in sorted(graph):
    if n not in state and (c := visit(n)):
      return c
  return None


def test_graph_sees_the_package():
  graph = _graph()
  assert {"lazyrl.engine.mbrl", "lazyrl.run.runner", "lazyrl.datasets.by_name", "lazyrl.cli.train",
          "scripts/train"} <= set(graph)
  assert "lazyrl.cli.train" in graph["scripts/train"]
  assert "lazyrl.engine.sac" in graph["lazyrl.engine.mbrl"]
  assert "benchmarks/floor" in graph["benchmarks/iteration_time"]


def test_no_import_circle():
  assert _cycle(_graph()) is None, " -> ".join(_cycle(_graph()))


def test_cycle_finder_finds_one():
  assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
  assert _cycle({"a": {"b"}, "b": set()}) is None


@pytest.mark.parametrize("module", sorted(m for m in _package_modules() if m != "lazyrl"))
def test_layers_import_only_downward(module):
  graph = _graph()
  layer = _layer(module)
  for dep in graph[module]:
    dep_layer = _layer(dep)
    if layer == "exact":
      assert dep_layer in EXACT_MAY_IMPORT, f"{module} imports {dep}"
    elif dep_layer == "exact":
      assert layer == "cli", f"{module} imports {dep}"
    else:
      assert dep_layer == layer or LAYERS[dep_layer] < LAYERS[layer], f"{module} imports {dep} (a layer above)"
