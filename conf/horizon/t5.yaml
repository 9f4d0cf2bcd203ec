# App. C horizon table: at most 5 low-level actions per VLM decision
name: t5
steps: 5
