# The published RxR-CE episodes (guide role) and MP3D scenes (sim=habitat), already on disk.
name: rxr_ce
embedded: false
root: data/datasets/RxR_VLNCE_v0
scenes: data/scene_datasets
role: guide
episodes: {val_unseen: 3669}
