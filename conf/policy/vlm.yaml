# The trained Goal2Pixel model (g2p/policies.py VLMPolicy); by default the training run of the same groups.
name: vlm
params:
  checkpoint: ${runs}/train/${dataset.name}-${scale.name}/${model.name}-${paradigm.name}-${history.name}-${loss.name}-${embedding.name}/model
  constrained: true
