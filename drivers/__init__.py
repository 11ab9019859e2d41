"""Hardware drivers and their simulated twins, behind small protocols."""
