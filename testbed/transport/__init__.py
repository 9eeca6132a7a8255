"""Zenoh plumbing (sessions, keys, the bus) and spawning and supervising processes."""
