# GT pixel / action with Gaussian pixel noise and a directive flip rate (g2p/policies.py)
name: noisy_oracle
pixel_sigma: 20.0
flip_rate: 0.1
