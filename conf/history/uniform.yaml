# Table 3a: Uniform History (g2p/history/)
name: uniform
strategy: uniform
params: {}
overlay: true
