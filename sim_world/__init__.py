"""insetnav sim_world."""
