# Table 3a: w/o Trajectory Overlay (ViKeyMem's frames, no dots) (g2p/history/)
name: vikeymem_no_overlay
strategy: vikeymem
params: {}
overlay: false
