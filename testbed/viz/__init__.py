"""Faces: figures (PNG) and the terminal progress bar."""
