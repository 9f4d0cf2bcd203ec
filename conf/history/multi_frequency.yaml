# Table 3a: Different Frequency (4 recent frames + sparse older ones) (g2p/history/)
name: multi_frequency
strategy: multi_frequency
params: {recent: 4}
overlay: true
