# Several trained models deciding each call together (g2p/policies.py VLMEnsemble; a research option, not the
# paper's: docs/cpu_instrument.md section 37): by the region rule, each directive's probability the members'
# mean and the forward pixel the mean of their pixels. The members must share this run's inputs (prompt, history).
#   policy=vlm_ensemble 'policy.params.checkpoints=[runs/research/T3/model,runs/research/S3/model]'
# The other parameters are vlm's (conf/policy/vlm.yaml).
name: vlm_ensemble
params:
  checkpoints: ???
  constrained: true
  decode: region
  stop_threshold: 0.5
  turn_threshold: 0.5
  digits: argmax
  turns: each
