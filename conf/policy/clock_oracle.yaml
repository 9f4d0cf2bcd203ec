# A diagnostic (g2p/policies.py ClockOracle): the GT's turns and forward pixels, STOP by a blind
# clock at the first call after stop_at low-level actions; stop_at null: chosen on the train
# corpus (the step count that ends the most GT rollouts within 3 m of the goal)
name: clock_oracle
params:
  corpus: ${runs}/data/${dataset.name}/${scale.name}/corpus/train
  stop_at: null
