"""The web console: the live map page the ground station serves with `--web` (server,
frames, the truth log's tail, replay of a flight folder; the page itself in static/)."""
