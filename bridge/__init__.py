"""The companion computer: streams a planned trajectory to a MAVLink vehicle, logs MCAP."""
