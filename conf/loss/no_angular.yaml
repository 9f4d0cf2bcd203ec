# Table 3b: without the angular loss
name: no_angular
num_weight: 0.3
ang_weight: 0.0
