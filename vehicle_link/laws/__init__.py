"""The formation laws of SPEC §3 as pure, vectorised numpy functions.

This package is the single home of every equation; the headless simulator (`gcs.simulate`),
the ground station and the per-vehicle agents all import it. It depends on numpy and scipy
only.
"""
