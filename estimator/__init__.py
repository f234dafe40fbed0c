"""Multi-drone target tracking (Kalman fusion of camera observations)."""
