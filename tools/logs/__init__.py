"""Flight-log tools on the companion's MCAP files: columns, analysis, replay, tlog, recover."""
