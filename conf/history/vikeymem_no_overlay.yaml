# Table 3a history strategy (g2p/history/, g2p/model/dataset.py)
name: vikeymem_no_overlay
