"""insetnav agent."""
