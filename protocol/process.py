"""What a flight process (the companion's or the plant's) sets for itself before numpy is imported.

Importing this module sets it, as :mod:`protocol.mavlink` sets ``MAVLINK20``: ``companion`` and
``plantsim`` import it first. One BLAS thread unless the environment says otherwise: the flight's
matrices are a few states wide, so OpenBLAS's worker threads never take part, and starting their
pool costs about 40 ms of CPU per library that loads OpenBLAS (numpy's and scipy's): 0.25 s of CPU
for the imports of numpy and scipy.linalg against 0.15 s with one thread (measured on a 2-core
machine). The campaign's launcher sets the same for its flights (``tools.campaign.flight.flight_env``).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
