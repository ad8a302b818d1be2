"""vla_agent."""
