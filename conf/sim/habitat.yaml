# habitat-sim 0.3 with MP3D (g2p/sim/habitat.py); imported only when selected.
name: habitat
