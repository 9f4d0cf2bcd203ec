"""Embedded CPU simulator: procedural scenes, numba raycaster, grid navigation."""
