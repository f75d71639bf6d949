"""kgm3po: knowledge-guided multi-task robot manipulation (MuJoCo tasks, scene graphs, KG-M3PO)."""

__version__ = "0.1.0"

from kgm3po.envs.registry import register_all as _register_all

_register_all()

import kgm3po.knowledge  # noqa: E402, F401  (registers the ``kg`` observation extension)
