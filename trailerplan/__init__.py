"""trailerplan: path planning for tugger trains.

A tractor towing passive off-axle, on-axle and three-point trailers, planned
with OMPL and checked with FCL for full-train clearance. The subpackages are
:mod:`trailerplan.kinematics`, :mod:`trailerplan.maps`,
:mod:`trailerplan.planner` and :mod:`trailerplan.service`.
"""
