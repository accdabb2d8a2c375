"""The offline design library: the thesis's design math on python-control objects (no I/O).

Tuners (:mod:`.pi`, :mod:`.pid`), the FFC and the compensators on transfer functions (:mod:`.ffc`,
:mod:`.compensators`, :mod:`.twodof`), analysis and responses, robustness, the
settling/undershoot frontier, the causal limit and the ff-2dof table generator
(:mod:`.feedforward`), and the python-control adapters of the flight's numbers (:mod:`.models`,
:mod:`.realise`). It imports the flight's design modules (:mod:`companion.design`) for the
shared numbers and closed forms; nothing under :mod:`companion` imports it. The report of
``python -m tools design`` is :mod:`tools.report`.
"""
