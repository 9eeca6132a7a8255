"""Robot agents, identical in centralized and distributed mode."""
