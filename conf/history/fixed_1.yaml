# Table 3a history strategy (g2p/history/, g2p/model/dataset.py)
name: fixed_1
