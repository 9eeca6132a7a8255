"""The testbed: scenario files, command line, and (later) the physics world and plumbing."""
