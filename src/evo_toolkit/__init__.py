"""evo_toolkit: deep-learning odometry with event cameras.

Subpackages follow the data flow of TartanEVO::

    simulation -> events -> representations -> flow -> pose -> trajectory -> metrics

Import the subpackages directly (``from evo_toolkit.events import Events``); this top-level module
only carries the version, so that ``import evo_toolkit`` stays cheap.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]
