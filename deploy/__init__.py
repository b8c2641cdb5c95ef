"""insetnav deploy."""
