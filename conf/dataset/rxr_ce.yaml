# The published RxR-CE episodes (guide role) and MP3D scenes (sim=habitat), already on disk.
# VLN-CE's RxR-CE task turns sliding off; Tables 2 and 3 use the en-US subset (experiments' languages).
name: rxr_ce
embedded: false
root: data/datasets/RxR_VLNCE_v0
scenes: data/scene_datasets
role: guide
multilingual: true
allow_sliding: false
episodes: {val_unseen: 3669}
