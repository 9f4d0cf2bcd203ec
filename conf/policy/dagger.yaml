# DAgger's rollout policy (g2p/policies.py DaggerMixture): at each call oracle_pixel's answer with
# probability beta (seeded by the episode id), else the trained VLM's. Evaluate it on split=train, then
# `python -m g2p onpolicy EVAL_FOLDER --base CORPUS --out DIR` labels the visited poses (g2p/data/onpolicy.py).
# The other parameters are vlm's (conf/policy/vlm.yaml).
name: dagger
params:
  beta: 0.5
  checkpoint: ${runs}/train/${dataset.name}-${scale.name}/${model.name}-${paradigm.name}-${history.name}-${loss.name}-${embedding.name}/model
  constrained: true
  decode: greedy
  stop_threshold: 0.5
  turn_threshold: 0.5
  digits: argmax
  turns: each
