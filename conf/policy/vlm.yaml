# The trained Goal2Pixel model; by default the training run of the same groups.
name: vlm
checkpoint: ${runs}/train/${dataset.name}-${scale.name}/${model.name}-${paradigm.name}-${history.name}-${loss.name}-${embedding.name}/model
constrained: true
