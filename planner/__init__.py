"""Global planning for robotic wireless energy transfer: pure computation, no I/O."""
