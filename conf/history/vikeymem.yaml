# Table 3a: ViKeyMem, the full model (App. D, Algorithm 1) (g2p/history/)
name: vikeymem
strategy: vikeymem
params: {}
overlay: true
