"""The exact domains of the paper's Figure 2 (docs/algorithm.md Parts 2–4), each a vmapped `lax.scan`.

* :mod:`.helicopter` — helicopter hover, SysID (iLQR) vs LAMPS (one LQR pass at hover);
* :mod:`.widetree` — WideTree, Hedge with SysID's classification loss vs LAMPS-MM's value loss;
* :mod:`.lds` — time-varying linear system, MLE vs value moment matching (FTRL);
* :func:`run_domain` — both algorithms of a domain over a batch of seeds, as a JSON-ready dict.
"""

from lazyrl.exact import helicopter, lds, widetree
from lazyrl.exact.experiments import DEFAULT_ITERATIONS, DOMAINS, make_config, run_domain
from lazyrl.exact.helicopter import HelicopterConfig
from lazyrl.exact.lds import LdsConfig
from lazyrl.exact.widetree import WideTreeConfig

__all__ = ["helicopter", "lds", "widetree", "DEFAULT_ITERATIONS", "DOMAINS", "make_config", "run_domain",
           "HelicopterConfig", "LdsConfig", "WideTreeConfig"]
