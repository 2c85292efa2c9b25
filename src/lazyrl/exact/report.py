"""Markdown tables of final numbers (mean ± standard error over seeds) from a run_domain result."""

from __future__ import annotations

import numpy as np

LABELS = {"sysid": "SysID", "lamps": "LAMPS", "lamps-mm": "LAMPS-MM"}


def _fmt(values, col, sci):
  v = np.asarray(values, dtype=float)[:, col]
  m, se = v.mean(), v.std() / np.sqrt(v.shape[0])
  return f"{m:.3e} ± {se:.1e}" if sci else f"{m:.3f} ± {se:.3f}"


def summary_table(result: dict) -> str:
  """Final-iteration numbers per algorithm (plus selected earlier iterations where they matter)."""
  s, dom = result["series"], result["domain"]
  algos = sorted({k.split("/")[0] for k in s}, key=lambda a: a != "sysid")
  last = len(result["samples"]) - 1
  n = len(result["seeds"])
  if dom == "helicopter":
    cols = [("real_cost", last, "real-world cost"), ("lqr_calls", last, "cumulative LQR calls"),
            ("model_cost", last, "cost in model"), ("expert_model_cost", last, "expert's cost in model"),
            ("model_error", last, "model error on ν")]
    sci = {"model_error"}
  elif dom == "widetree":
    cols = [("p_good", last, "P(M good)"), ("p_bad", last, "P(M bad)"),
            ("real_cost", last, "expected real cost of played policy")]
    sci = set()
  else:
    cols = [("real_cost", c, f"real-world cost, iteration {c}") for c in sorted({1, min(5, last), last})]
    sci = {"real_cost"}
  header = "| algorithm | " + " | ".join(f"{name} (it. {c})" if dom != "lds" else name for _, c, name in cols) + " |"
  lines = [header, "|" + " --- |" * (len(cols) + 1)]
  for algo in algos:
    cells = [_fmt(s[f"{algo}/{m}"], c, m in sci) for m, c, _ in cols]
    lines.append(f"| {LABELS.get(algo, algo)} | " + " | ".join(cells) + " |")
  expert = result["expert"]["real_cost"]
  exp = f"{expert:.3e}" if dom == "lds" else f"{expert:.3f}"
  lines.append(f"\nExpert real-world cost: {exp}. Mean ± standard error over {n} seeds; "
               f"iteration {last} = {result['samples'][last]} real-world samples.")
  return "\n".join(lines)
