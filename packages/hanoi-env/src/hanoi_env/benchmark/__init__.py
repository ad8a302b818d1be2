"""hanoi-bench: the paper's evaluation protocol for any installed agent."""
