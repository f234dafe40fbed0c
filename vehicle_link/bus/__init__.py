"""The swarm bus: wire schema (`schema`), key expressions (`keys`) and Zenoh I/O (`zenoh_io`)."""
