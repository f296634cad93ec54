"""Cameras, projection, rays and frame changes. Imports nothing of the kit but constants."""
