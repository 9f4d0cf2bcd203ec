# InternVL3-8B (App. B): 448 px, vision encoder frozen, LLM + projector trained, bf16,
# AdamW lr 2e-5, DeepSpeed ZeRO-3. path: a local copy of the -hf checkpoint or its hub id.
name: internvl3_8b
path: OpenGVLab/InternVL3-8B-hf
image_size: 448
patch_size: 14
freeze_vision: true
dtype: bfloat16
lr: 2.0e-5
deepspeed: conf/deepspeed/zero3.json
