"""Global route over an optional static map: it only chooses the planner's goal.

``params`` (RouteParams), ``grid`` (occupancy grids from segments and circles or from a
Nav2 map_server map file), ``plan`` (distance field, line of sight, :class:`Route`),
``known`` (the map's geometry in the scan) and ``observed`` (without a map: a grid of what
the robot's own scans showed to be static, routed over by the same :class:`Route`).
Nothing is imported here, so that :mod:`agent.params` can load ``agent.route.params``
without pulling in the route's scipy graph code.
"""

from __future__ import annotations

__all__: list[str] = []
