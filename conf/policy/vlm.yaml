# The trained Goal2Pixel model (g2p/policies.py VLMPolicy); by default the training run of the same groups.
name: vlm
params:
  checkpoint: ${runs}/train/${dataset.name}-${scale.name}/${model.name}-${paradigm.name}-${history.name}-${loss.name}-${embedding.name}/model
  constrained: true
  # greedy (the default), or region: a directive where its exact answer's probability reaches its
  # threshold, else the pixel inside the RGB image (g2p/model/decode.py region_first; pixel paradigm;
  # a deviation from greedy decoding, named in the report's row label: choose thresholds on val_seen,
  # never on the reported split)
  decode: greedy
  stop_threshold: 0.5
  # or set per checkpoint before any episode: +policy.params.stop_share=S stops at a share S of the training run's
  # held-out non-STOP states (+policy.params.stop_share_samples, default 512; g2p/calibrate.py). It is not a key
  # here because a null key would change every evaluation's identity.
  turn_threshold: 0.5
  digits: argmax  # with decode=region: argmax, or mean (each number the mean of its leading digit)
  # with decode=region: each (a turn where its own answer reaches turn_threshold) or pooled (where the two
  # turns' summed probability does, towards the more probable side)
  turns: each
