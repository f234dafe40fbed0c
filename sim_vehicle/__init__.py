"""Point-mass MAVLink vehicle emulator and the vehicle dynamics it shares with `swarm sim`."""
