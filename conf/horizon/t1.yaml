# App. C horizon table: at most 1 low-level actions per VLM decision
name: t1
steps: 1
