# Table 3b: directive and trajectory semantic embeddings (Sec. 3.3.1)
name: both
directive: true
trajectory: true
