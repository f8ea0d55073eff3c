"""Closed-form coordination, shared by the planner (offline, in SUMO) and the mainframe (at run
time): energy-optimal arcs (``arcs``), the earliest feasible arrival and its profile
(``optimal``) and the FIFO coordinator of one conflict zone (``coordinator``). Pure
Python/numpy: no simulator, no clock."""
