# reference policy (g2p/policies.py)
name: forward_only
