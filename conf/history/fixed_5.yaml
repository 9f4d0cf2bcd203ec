# Table 3a: Fixed-Interval (5-step) (g2p/history/)
name: fixed_5
strategy: fixed_interval
params: {interval: 5}
overlay: true
