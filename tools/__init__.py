"""Offline tools on top of the companion and the plant: SITL runs, design math, log analysis.

Importing the package sets one BLAS thread, as :mod:`protocol.process` sets it for the flight
processes, unless the environment says otherwise: ``tools sitl``, the benches and campaigns fork
their flights from their own process (:func:`tools.sitl.start_program`), which a pool of OpenBLAS
threads, started when numpy is first imported, would forbid; the design math's matrices are a few
states wide, too small for BLAS threads to take part. (Set here rather than by importing
:mod:`protocol.process`, which would load pymavlink's dialect into every tool: 40 ms.)
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
