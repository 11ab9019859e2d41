"""The simulated world: a room, a skid-steer base with the ATRV-Mini's footprint, a walking subject, ideal sensing."""
