# Table 2 output paradigm (g2p/paradigms.py)
name: action_pixel_seq
