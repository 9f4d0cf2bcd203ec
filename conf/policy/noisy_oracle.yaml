# GT pixel / action with Gaussian pixel noise (000-999 units) and a directive flip rate (g2p/policies.py);
# window: canvas (a jittered pixel may land on a directive pad) | rgb (kept inside the RGB image)
name: noisy_oracle
params: {pixel_sigma: 20.0, flip_rate: 0.1, window: canvas}
