"""What runs the robots: the centralized loop; distributed mode's physics server, robot processes and orchestrator."""
