"""Experiments over rounds: one round in either mode, HIL rounds, the scheme comparison."""
