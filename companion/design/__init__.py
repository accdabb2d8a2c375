"""The flight's knowledge of the aircraft: models, parameter records, closed forms, realisation (no I/O).

Numpy only: a flight builds its controller from these modules at start-up and loads neither
scipy nor python-control. The offline design math that produced the shipped numbers (tuners,
the FFC and 2-DOF constructions on transfer functions, robustness, the frontier, the causal limit)
is the library :mod:`tools.design`.
"""
