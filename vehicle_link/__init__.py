"""Per-vehicle agent: the formation laws, the mission schema and (later) the MAVLink link."""
