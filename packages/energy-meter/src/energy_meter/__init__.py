"""energy_meter."""
