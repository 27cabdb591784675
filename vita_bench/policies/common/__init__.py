"""Building blocks shared by the built-in policies (and available to plugins)."""
