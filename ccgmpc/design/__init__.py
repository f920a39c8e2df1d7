"""The offline design: spec, model, terminal sets, backward sequences and certificate."""
