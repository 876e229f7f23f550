"""reachgrasp: workspace-aware online grasp planning (Akinola, Varley, Chen, Allen), as a library."""

__version__ = "0.1.0"
