"""Offline tools on top of the companion and the plant: SITL runs, design math, log analysis.

Importing the package sets one BLAS thread, as the flight processes have (:mod:`protocol.process`),
unless the environment says otherwise: ``tools sitl``, the benches and campaigns fork their flights
from their own process (:func:`tools.sitl.start_program`), which a pool of OpenBLAS threads,
started when numpy is first imported, would forbid; the design math's matrices are a few states
wide, too small for BLAS threads to take part.
"""

import protocol.process  # noqa: F401
