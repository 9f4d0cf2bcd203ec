# App. C horizon table: at most 10 low-level actions per VLM decision
name: t10
steps: 10
