"""The emulated world: the one PyBullet client (world.py, physics_round.py) and the pure noise models of sensors, clocks and network."""
