# Table 3a: Fixed-Interval (1-step) (g2p/history/)
name: fixed_1
strategy: fixed_interval
params: {interval: 1}
overlay: true
