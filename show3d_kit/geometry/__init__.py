"""Cameras, projection, rays and frame changes (numpy and torch alike). It may import the
top-level modules only."""
