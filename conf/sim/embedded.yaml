# Procedural scenes, numba raycaster, grid navigation: CPU only (g2p/sim/embedded). Its own grid
# follower made the embedded _gt files (follower=vlnce_compat runs VLN-CE's instead).
name: embedded
follower: native
