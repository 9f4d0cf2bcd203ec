# Table 3b: without the numeric loss
name: no_numeric
num_weight: 0.0
ang_weight: 0.03
