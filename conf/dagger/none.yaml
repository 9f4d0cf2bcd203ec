# No DAgger rounds: the model as Sec. 3.2 trains it, on the GT corpus only (the paper's setting).
name: none
rounds: 0
