"""center package."""
