"""Admin calibration: still-recording offsets, the guided six-position procedure, separation,
history, activate / roll back, re-queue of affected windows."""
