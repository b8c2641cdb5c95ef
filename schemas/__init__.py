"""insetnav schemas."""
