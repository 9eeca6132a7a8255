"""Scenario files into typed values, and who is on the floor: pure, no physics and no transport."""
