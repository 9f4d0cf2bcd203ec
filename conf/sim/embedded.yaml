# Procedural scenes, numba raycaster, grid navigation: CPU only (g2p/sim/embedded).
name: embedded
