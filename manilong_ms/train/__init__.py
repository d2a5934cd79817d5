"""Training: tables of labelled examples, objectives of the three networks, the trainer, checkpoints."""
