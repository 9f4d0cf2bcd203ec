# The published R2R-CE v1-3 episodes and MP3D scenes (sim=habitat), already on disk.
name: r2r_ce
embedded: false
root: data/datasets/R2R_VLNCE_v1-3_preprocessed
scenes: data/scene_datasets
episodes: {train: 10819, val_seen: 778, val_unseen: 1839}
