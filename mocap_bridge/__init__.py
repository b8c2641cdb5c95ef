"""insetnav mocap_bridge."""
