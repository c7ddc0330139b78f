"""The `refine` stage's own model: a small box-regression + person-classification head (Algorithm 1's
Regress_and_Classify), its training data from gt, training, evaluation and checkpoints."""
