"""nsm_agent."""
