"""The NSGA-II job runner: job spec, ask/tell driver with array state, and the claim/evaluate/commit loop."""
