# Table 3b: CE + 0.3 numeric + 0.03 angular (App. B)
name: full
num_weight: 0.3
ang_weight: 0.03
