# reference policy (g2p/policies.py)
name: oracle_action
