# Tiny InternVL3-architecture model built offline with random weights (g2p/model/vlm.py):
# CPU tests and laptop runs. lr is the tiny model's (a random init needs more than 2e-5).
name: tiny
path: null
image_size: 112
patch_size: 14
freeze_vision: true
dtype: float32
lr: 1.0e-3
deepspeed: null
