# App. C horizon table: at most 2 low-level actions per VLM decision
name: t2
steps: 2
