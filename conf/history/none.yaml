# Table 3a: w/o History Images (g2p/history/)
name: none
strategy: none
params: {}
overlay: true
