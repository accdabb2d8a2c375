"""The companion: a fixed-rate roll loop that flies an autopilot over MAVLink and records everything."""

import protocol.process  # noqa: F401  (one BLAS thread, set before numpy is imported)
