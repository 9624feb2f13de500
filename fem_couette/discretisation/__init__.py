"""Meshes of the radial section, point sampling, transfer between meshes, error indicators and the size
of a run."""
