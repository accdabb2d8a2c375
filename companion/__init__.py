"""The companion: a fixed-rate roll loop that flies an autopilot over MAVLink and records everything."""
