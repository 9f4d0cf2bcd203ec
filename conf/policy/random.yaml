# reference policy (g2p/policies.py)
name: random
