# A diagnostic (g2p/policies.py HalfOracle): oracle: region (the GT region, the VLM's forward pixel
# inside the image) | pixel (the VLM's region, the GT forward pixel where both say forward) |
# stop (the GT's turns and pixels, the VLM's STOP) | move (the VLM's turns and pixels, the GT's STOP);
# the other parameters are vlm's (conf/policy/vlm.yaml)
name: half_oracle
params:
  oracle: region
  checkpoint: ${runs}/train/${dataset.name}-${scale.name}/${model.name}-${paradigm.name}-${history.name}-${loss.name}-${embedding.name}/model
  constrained: true
  digits: argmax
