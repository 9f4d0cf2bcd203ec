# habitat-sim 0.3 with MP3D (g2p/sim/habitat.py); imported only when selected. VLN-CE's _gt
# rollouts come from its ShortestPathFollowerCompat, ported as follower=vlnce_compat.
name: habitat
follower: vlnce_compat
