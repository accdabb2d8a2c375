"""The companion: a fixed-rate roll loop that flies an autopilot over MAVLink and records everything."""

import os as _os

# One BLAS thread unless the environment says otherwise, set before numpy is imported: the flight's
# matrices are a few states wide, so OpenBLAS's worker threads never take part, and starting their
# pool costs about 40 ms of CPU per library that loads OpenBLAS (numpy's and scipy's): 0.25 s of CPU
# for the imports of numpy and scipy.linalg against 0.15 s with one thread (measured on a 2-core
# machine). The campaign's launcher sets the same for its flights (tools.campaign.flight.flight_env).
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
