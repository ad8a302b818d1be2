"""hanoi_env."""
