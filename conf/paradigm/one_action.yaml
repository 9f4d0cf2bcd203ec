# Table 2 output paradigm (g2p/paradigms.py)
name: one_action
